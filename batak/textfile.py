"""Configuration files' bytes as text: one rule, one message, for every loader."""

from __future__ import annotations

from batak.errors import ConfigError


def config_text(raw: bytes, name: str) -> str:
    """UTF-8 text, a leading byte-order mark accepted (some editors write one); other
    bytes are a ConfigError naming the file, the byte and where it is."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{name}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                          f"{exc.start}); save the file as UTF-8") from exc

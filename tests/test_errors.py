"""The error tree: every exception class batak defines lives in ``batak.errors``, and the
tree drawn in its docstring is the classes' own (names, parents, stated exit codes)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import batak
from batak import errors

NOT_IMPORTED = ("batak.__main__", "batak.store.migrations.env")
"""Scripts, not modules: importing them runs them (the CLI; alembic's migration environment,
which needs a migration in progress)."""


def _modules():
    """Every module of the installed package."""
    yield batak
    for info in pkgutil.walk_packages(batak.__path__, prefix="batak."):
        if info.name not in NOT_IMPORTED:
            yield importlib.import_module(info.name)


def _exception_classes():
    seen = {}
    for mod in _modules():
        for _, cls in inspect.getmembers(mod, inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__.startswith("batak"):
                seen[f"{cls.__module__}.{cls.__qualname__}"] = cls
    return seen


def _drawn_tree() -> dict[str, tuple[str | None, str]]:
    """name -> (parent in the drawing, its line's text), from the docstring's literal block."""
    block = errors.__doc__.split("::\n", 1)[1]
    tree: dict[str, tuple[str | None, str]] = {}
    stack: list[tuple[int, str]] = []
    for line in block.splitlines():
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        name, _, text = line.strip().partition(" ")
        while stack and stack[-1][0] >= indent:
            stack.pop()
        tree[name] = (stack[-1][1] if stack else None, text.strip())
        stack.append((indent, name))
    return tree


def test_every_exception_class_is_defined_in_errors():
    classes = _exception_classes()
    assert "batak.errors.BatakError" in classes  # the walk found the package's modules
    elsewhere = sorted(q for q, cls in classes.items() if cls.__module__ != "batak.errors")
    assert elsewhere == [], f"exception classes outside batak.errors: {elsewhere}"


def test_the_docstring_draws_every_class_with_its_parent():
    tree = _drawn_tree()
    defined = {cls.__name__: cls for cls in _exception_classes().values()}
    assert sorted(tree) == sorted(defined)
    for name, (parent, text) in tree.items():
        cls = defined[name]
        assert text, f"{name} has no line of its own in the tree"
        base = cls.__bases__[0]
        drawn = "Exception" if parent is None else parent
        assert base.__name__ == drawn, f"{name}: drawn under {drawn}, derives from {base.__name__}"
        stated = re.match(r"exit (\d+):", text)
        if stated:
            assert cls.exit_code == int(stated.group(1)), name


def test_the_tree_reads_its_own_indentation():
    """The drawing's parser, on a drawing whose answer is known (so the test above cannot
    pass by reading every line as a root)."""
    tree = _drawn_tree()
    assert tree["BatakError"][0] is None
    assert tree["BoardVersionError"][0] == "BoardProtocolError"
    assert tree["LeaseLost"][0] == "StoreError"
    assert tree["DemoInterrupted"][0] == "BatakError"

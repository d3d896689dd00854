"""The built-in protocols and rig file, installed as ``batak.protocols`` (see batak/builtin.py)."""

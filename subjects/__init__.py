"""The simulated subjects, installed as ``batak.subjects`` (see batak/builtin.py)."""

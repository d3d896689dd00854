"""Tests of the study database (batak.store)."""

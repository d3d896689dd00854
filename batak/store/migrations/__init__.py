"""Alembic migrations of the study database, shipped inside the package (see migrate.py)."""

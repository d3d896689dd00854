"""Alembic environment: always run on a connection handed over by ``batak.store.migrate``.

The connection comes from ``batak.store.db.make_engine``, so on SQLite it already has
the pragmas and the BEGIN fix; that is what makes ``transactional_ddl`` true here.
"""

from alembic import context

from batak.store.migrate import VERSION_TABLE
from batak.store.schema import metadata

connection = context.config.attributes.get("connection")
if connection is None:
    raise RuntimeError("batak migrations run through batak.store.migrate, not the alembic CLI")

context.configure(
    connection=connection,
    target_metadata=metadata,
    version_table=VERSION_TABLE,
    transactional_ddl=True,
    render_as_batch=True,  # SQLite can ALTER only by copying tables
)
with context.begin_transaction():
    context.run_migrations()

"""Distributed mode: job attempts and worker leases, insertion order without rowid, blob storage.

- jobs.attempt / worker / heartbeat_at: a re-delivered job (its worker died) is taken over by
  another worker, and only the attempt that owns the row may write progress or the result.
- clips.seq / jobs.seq: a stable order for rows made in the same instant (SQLite's rowid did this;
  PostgreSQL has none). Existing SQLite rows keep their order (seq = rowid).
- blobs: clip and result bytes when LOCOMOTION_STORAGE=database.
- idempotency_keys: the answers kept for Idempotency-Key (created here unless a build between the
  first release and migrations made it already with CREATE TABLE IF NOT EXISTS).

Revision ID: 0002
Revises: 0001
"""
from alembic import op
import sqlalchemy as sa

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("jobs", sa.Column("attempt", sa.Integer, nullable=False, server_default="0"))
    op.add_column("jobs", sa.Column("worker", sa.Text))
    op.add_column("jobs", sa.Column("heartbeat_at", sa.Double))
    op.add_column("jobs", sa.Column("seq", sa.Integer, nullable=False, server_default="0"))
    op.add_column("clips", sa.Column("seq", sa.Integer, nullable=False, server_default="0"))
    if op.get_bind().dialect.name == "sqlite":
        op.execute("UPDATE clips SET seq = rowid")
        op.execute("UPDATE jobs SET seq = rowid")
    op.create_table(
        "blobs",
        sa.Column("key", sa.Text, primary_key=True),
        sa.Column("data", sa.LargeBinary, nullable=False),
        sa.Column("size", sa.Integer, nullable=False),
        sa.Column("created_at", sa.Double, nullable=False),
    )


    if "idempotency_keys" not in sa.inspect(op.get_bind()).get_table_names():
        op.create_table(
            "idempotency_keys",
            sa.Column("session_id", sa.Text, sa.ForeignKey("sessions.id", ondelete="CASCADE"), primary_key=True),
            sa.Column("scope", sa.Text, primary_key=True),
            sa.Column("key", sa.Text, primary_key=True),
            sa.Column("fingerprint", sa.Text, nullable=False),
            sa.Column("status", sa.Integer),
            sa.Column("headers", sa.Text),
            sa.Column("body", sa.LargeBinary),
            sa.Column("created_at", sa.Double, nullable=False),
        )


def downgrade() -> None:
    op.drop_table("idempotency_keys")
    op.drop_table("blobs")
    for table, column in (("clips", "seq"), ("jobs", "seq"), ("jobs", "heartbeat_at"), ("jobs", "worker"),
                          ("jobs", "attempt")):
        with op.batch_alter_table(table) as batch:
            batch.drop_column(column)

"""Distributed mode: jobs.sent_at, when the job's queue message was published.

A job row is written before its message is sent; an API process that dies in between leaves a
queued job no worker hears of. sent_at stays empty until the message is out, so a sweeper (in
every API process and worker) can send the messages that never were. Existing rows keep it empty:
their queued jobs are sent once more, which the claim by attempt makes harmless.

Revision ID: 0003
Revises: 0002
"""
from alembic import op
import sqlalchemy as sa

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("jobs", sa.Column("sent_at", sa.Double))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("sent_at")

"""job deaths: a worker's death is counted apart from the job's errors, with a back-off; a done job's
follow-ups are an outbox the sweep completes

Revision ID: 0008_job_deaths
Revises: 0007_job_parts
Create Date: 2026-12-24 03:38:46.649525
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0008_job_deaths'
down_revision: str | None = '0007_job_parts'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # The batch rebuild on SQLite must keep AUTOINCREMENT (0006): ids are never handed out twice.
    # Existing rows get no deaths and nothing pending: a job done before this ran had its follow-ups queued.
    with op.batch_alter_table('job', schema=None, table_kwargs={'sqlite_autoincrement': True}) as batch_op:
        batch_op.add_column(sa.Column('deaths', sa.Integer(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('not_before', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True))
        batch_op.add_column(sa.Column('followups_pending', sa.Boolean(), nullable=False,
                                      server_default=sa.false()))
        batch_op.create_index(batch_op.f('ix_job_followups_pending'), ['followups_pending'], unique=False)


def downgrade() -> None:
    # A death-delayed job keeps its place in the queue; a pending outbox is dropped (its follow-ups are
    # asked for again by a re-run of the stage).
    with op.batch_alter_table('job', schema=None, table_kwargs={'sqlite_autoincrement': True}) as batch_op:
        batch_op.drop_index(batch_op.f('ix_job_followups_pending'))
        batch_op.drop_column('followups_pending')
        batch_op.drop_column('not_before')
        batch_op.drop_column('deaths')

"""sighting proposals: other places a tracked lesion appears, kept until a physician accepts or
dismisses them (a dismissal is kept for good)

Revision ID: 0009_sighting_proposals
Revises: 0008_job_deaths
Create Date: 2026-12-24 06:34:50.722660
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0009_sighting_proposals'
down_revision: str | None = '0008_job_deaths'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('sighting_proposal',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('source_prompt_id', sa.Integer(), nullable=False),
    sa.Column('track_id', sa.Integer(), nullable=True),
    sa.Column('frame', sa.Integer(), nullable=False),
    sa.Column('x0', sa.Float(), nullable=False),
    sa.Column('y0', sa.Float(), nullable=False),
    sa.Column('x1', sa.Float(), nullable=False),
    sa.Column('y1', sa.Float(), nullable=False),
    sa.Column('score', sa.Float(), nullable=False),
    sa.Column('components', sa.JSON(), nullable=False),
    sa.Column('node', sa.Integer(), nullable=True),
    sa.Column('rank', sa.Integer(), nullable=False),
    sa.Column('status', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('decided_by', sa.Integer(), nullable=True),
    sa.Column('decided_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True),
    sa.Column('prompt_id', sa.Integer(), nullable=True),
    sa.Column('engine', sa.JSON(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['decided_by'], ['user.id'], name=op.f('fk_sighting_proposal_decided_by_user')),
    sa.ForeignKeyConstraint(['job_id'], ['job.id'], name=op.f('fk_sighting_proposal_job_id_job'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_sighting_proposal_procedure_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['prompt_id'], ['prompt.id'], name=op.f('fk_sighting_proposal_prompt_id_prompt'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['source_prompt_id'], ['prompt.id'], name=op.f('fk_sighting_proposal_source_prompt_id_prompt'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['track_id'], ['track.id'], name=op.f('fk_sighting_proposal_track_id_track'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_sighting_proposal')),
    sa.UniqueConstraint('prompt_id', name=op.f('uq_sighting_proposal_prompt_id')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('sighting_proposal', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_sighting_proposal_procedure_id'), ['procedure_id'], unique=False)
        batch_op.create_index('ix_sighting_proposal_source_status', ['source_prompt_id', 'status'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('sighting_proposal', schema=None) as batch_op:
        batch_op.drop_index('ix_sighting_proposal_source_status')
        batch_op.drop_index(batch_op.f('ix_sighting_proposal_procedure_id'))

    op.drop_table('sighting_proposal')

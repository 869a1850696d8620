"""layer 4: identity runs, pairs, decisions

Revision ID: 0005_identity
Revises: 0004_local3d
Create Date: 2026-12-13 17:54:02.115101
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0005_identity'
down_revision: str | None = '0004_local3d'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('decision',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('a', sa.Integer(), nullable=False),
    sa.Column('b', sa.Integer(), nullable=False),
    sa.Column('action', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.Column('note', sqlmodel.sql.sqltypes.AutoString(length=2000), nullable=False),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_decision_procedure_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['user_id'], ['user.id'], name=op.f('fk_decision_user_id_user')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_decision'))
    )
    with op.batch_alter_table('decision', schema=None) as batch_op:
        batch_op.create_index('ix_decision_procedure_at', ['procedure_id', 'id'], unique=False)

    op.create_table('identity_run',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('engine', sa.JSON(), nullable=False),
    sa.Column('track_ids', sa.JSON(), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['job.id'], name=op.f('fk_identity_run_job_id_job'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_identity_run_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_identity_run')),
    sa.UniqueConstraint('procedure_id', name=op.f('uq_identity_run_procedure_id'))
    )
    op.create_table('identity_pair',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('a', sa.Integer(), nullable=False),
    sa.Column('b', sa.Integer(), nullable=False),
    sa.Column('score', sa.Float(), nullable=False),
    sa.Column('components', sa.JSON(), nullable=False),
    sa.Column('proposal', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('reason', sqlmodel.sql.sqltypes.AutoString(length=500), nullable=False),
    sa.Column('cannot_link_frame', sa.Integer(), nullable=True),
    sa.Column('gap_registry', sa.Integer(), nullable=False),
    sa.Column('gap_frames', sa.Integer(), nullable=False),
    sa.Column('gap_seconds', sa.Float(), nullable=True),
    sa.Column('shared_nodes', sa.JSON(), nullable=False),
    sa.Column('views', sa.JSON(), nullable=True),
    sa.ForeignKeyConstraint(['a'], ['track.id'], name=op.f('fk_identity_pair_a_track'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['b'], ['track.id'], name=op.f('fk_identity_pair_b_track'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_identity_pair_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_identity_pair')),
    sa.UniqueConstraint('procedure_id', 'a', 'b', name=op.f('uq_identity_pair_procedure_id'))
    )
    with op.batch_alter_table('identity_pair', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_identity_pair_procedure_id'), ['procedure_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('identity_pair', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_identity_pair_procedure_id'))

    op.drop_table('identity_pair')
    op.drop_table('identity_run')
    with op.batch_alter_table('decision', schema=None) as batch_op:
        batch_op.drop_index('ix_decision_procedure_at')

    op.drop_table('decision')

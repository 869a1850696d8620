"""layer 3: local clouds

Revision ID: 0004_local3d
Revises: 0003_tracks
Create Date: 2026-12-13 17:50:08.959897
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0004_local3d'
down_revision: str | None = '0003_tracks'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('local_cloud',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('track_id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('ply_file', sqlmodel.sql.sqltypes.AutoString(length=512), nullable=False),
    sa.Column('viser_file', sqlmodel.sql.sqltypes.AutoString(length=512), nullable=False),
    sa.Column('point_count', sa.Integer(), nullable=False),
    sa.Column('extent', sa.Float(), nullable=False),
    sa.Column('score', sa.Float(), nullable=False),
    sa.Column('feasible', sa.Boolean(), nullable=False),
    sa.Column('scale', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('summary', sa.JSON(), nullable=False),
    sa.Column('engine_name', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('engine_version', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['job.id'], name=op.f('fk_local_cloud_job_id_job'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_local_cloud_procedure_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['track_id'], ['track.id'], name=op.f('fk_local_cloud_track_id_track'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_local_cloud')),
    sa.UniqueConstraint('track_id', name=op.f('uq_local_cloud_track_id'))
    )
    with op.batch_alter_table('local_cloud', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_local_cloud_procedure_id'), ['procedure_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('local_cloud', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_local_cloud_procedure_id'))

    op.drop_table('local_cloud')

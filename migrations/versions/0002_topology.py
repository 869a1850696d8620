"""layer 1: topology runs, nodes, revisit events

Revision ID: 0002_topology
Revises: 0001_foundation
Create Date: 2026-12-13 17:40:05.934844
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0002_topology'
down_revision: str | None = '0001_foundation'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('revisit_event',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('variant', sqlmodel.sql.sqltypes.AutoString(length=32), nullable=False),
    sa.Column('video_frame', sa.Integer(), nullable=False),
    sa.Column('registry_index', sa.Integer(), nullable=False),
    sa.Column('node_id', sa.Integer(), nullable=False),
    sa.Column('gap', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_revisit_event_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_revisit_event'))
    )
    with op.batch_alter_table('revisit_event', schema=None) as batch_op:
        batch_op.create_index('ix_revisit_event_procedure_variant', ['procedure_id', 'variant', 'video_frame'], unique=False)

    op.create_table('topo_node',
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('node_id', sa.Integer(), nullable=False),
    sa.Column('first_frame', sa.Integer(), nullable=False),
    sa.Column('last_frame', sa.Integer(), nullable=False),
    sa.Column('key_frame', sa.Integer(), nullable=False),
    sa.Column('view_frames', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_topo_node_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('procedure_id', 'node_id', name=op.f('pk_topo_node'))
    )
    op.create_table('topology_run',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('schema_version', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('descriptor_name', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('descriptor_version', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('stride', sa.Integer(), nullable=False),
    sa.Column('registry_size', sa.Integer(), nullable=False),
    sa.Column('node_count', sa.Integer(), nullable=False),
    sa.Column('reject_count', sa.Integer(), nullable=False),
    sa.Column('entry_cut_frame', sa.Integer(), nullable=False),
    sa.Column('entry_cut_registry', sa.Integer(), nullable=False),
    sa.Column('cut_source', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('adopted_variant', sqlmodel.sql.sqltypes.AutoString(length=32), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('variant_table', sa.JSON(), nullable=False),
    sa.Column('artifact_dir', sqlmodel.sql.sqltypes.AutoString(length=512), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['job.id'], name=op.f('fk_topology_run_job_id_job'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_topology_run_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_topology_run')),
    sa.UniqueConstraint('procedure_id', name=op.f('uq_topology_run_procedure_id'))
    )


def downgrade() -> None:
    op.drop_table('topology_run')
    op.drop_table('topo_node')
    with op.batch_alter_table('revisit_event', schema=None) as batch_op:
        batch_op.drop_index('ix_revisit_event_procedure_variant')

    op.drop_table('revisit_event')

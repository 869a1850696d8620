"""track corrections: a track's keyframes, the queue of corrections, the origin of each frame's box

Revision ID: 0010_track_corrections
Revises: 0009_sighting_proposals
Create Date: 2026-12-24 06:35:00.394318
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0010_track_corrections'
down_revision: str | None = '0009_sighting_proposals'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('track_correction',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('track_id', sa.Integer(), nullable=False),
    sa.Column('action', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('frame', sa.Integer(), nullable=True),
    sa.Column('box', sa.JSON(), nullable=True),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('status', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('message', sqlmodel.sql.sqltypes.AutoString(length=500), nullable=False),
    sa.Column('tracks', sa.JSON(), nullable=False),
    sa.Column('undone_by', sa.Integer(), nullable=True),
    sa.Column('before', sa.LargeBinary(), nullable=True),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.Column('finished_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True),
    sa.ForeignKeyConstraint(['job_id'], ['job.id'], name=op.f('fk_track_correction_job_id_job'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_track_correction_procedure_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['user_id'], ['user.id'], name=op.f('fk_track_correction_user_id_user')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_track_correction')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('track_correction', schema=None) as batch_op:
        batch_op.create_index('ix_track_correction_procedure_status', ['procedure_id', 'status'], unique=False)

    op.create_table('track_keyframe',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('track_id', sa.Integer(), nullable=False),
    sa.Column('frame', sa.Integer(), nullable=False),
    sa.Column('x0', sa.Float(), nullable=False),
    sa.Column('y0', sa.Float(), nullable=False),
    sa.Column('x1', sa.Float(), nullable=False),
    sa.Column('y1', sa.Float(), nullable=False),
    sa.Column('kind', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('created_by', sa.Integer(), nullable=True),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['created_by'], ['user.id'], name=op.f('fk_track_keyframe_created_by_user')),
    sa.ForeignKeyConstraint(['track_id'], ['track.id'], name=op.f('fk_track_keyframe_track_id_track'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_track_keyframe')),
    sa.UniqueConstraint('track_id', 'frame', name=op.f('uq_track_keyframe_track_id')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('track_keyframe', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_track_keyframe_track_id'), ['track_id'], unique=False)

    # Tracks made before this were never corrected, and their frames came from the tracker. The rebuild of
    # track on SQLite keeps AUTOINCREMENT (0006): ids are never handed out twice.
    with op.batch_alter_table('track', schema=None, table_kwargs={'sqlite_autoincrement': True}) as batch_op:
        batch_op.add_column(sa.Column('corrections', sa.Integer(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('corrected_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True))

    with op.batch_alter_table('track_frame', schema=None) as batch_op:
        batch_op.add_column(sa.Column('origin', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False,
                                      server_default='propagated'))



def downgrade() -> None:
    with op.batch_alter_table('track_frame', schema=None) as batch_op:
        batch_op.drop_column('origin')

    with op.batch_alter_table('track', schema=None, table_kwargs={'sqlite_autoincrement': True}) as batch_op:
        batch_op.drop_column('corrected_at')
        batch_op.drop_column('corrections')

    with op.batch_alter_table('track_keyframe', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_track_keyframe_track_id'))

    op.drop_table('track_keyframe')
    with op.batch_alter_table('track_correction', schema=None) as batch_op:
        batch_op.drop_index('ix_track_correction_procedure_status')

    op.drop_table('track_correction')

"""patients: pseudonymous groups of procedures (a keyed hash of the key, never the key), links of a
later procedure to an earlier one, and physician decisions on lesion pairs across them

Revision ID: 0011_patients
Revises: 0010_track_corrections
Create Date: 2026-12-24 06:56:44.582585
"""
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0011_patients'
down_revision: str | None = '0010_track_corrections'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('patient',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('key_hash', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('created_by', sa.Integer(), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['created_by'], ['user.id'], name=op.f('fk_patient_created_by_user')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_patient')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('patient', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_patient_key_hash'), ['key_hash'], unique=True)

    op.create_table('crossdecision',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('earlier_id', sa.Integer(), nullable=False),
    sa.Column('later_id', sa.Integer(), nullable=False),
    sa.Column('a', sa.Integer(), nullable=False),
    sa.Column('b', sa.Integer(), nullable=False),
    sa.Column('action', sqlmodel.sql.sqltypes.AutoString(length=16), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('note', sqlmodel.sql.sqltypes.AutoString(length=500), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['earlier_id'], ['procedure.id'], name=op.f('fk_crossdecision_earlier_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['later_id'], ['procedure.id'], name=op.f('fk_crossdecision_later_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['user_id'], ['user.id'], name=op.f('fk_crossdecision_user_id_user')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_crossdecision')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('crossdecision', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_crossdecision_earlier_id'), ['earlier_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_crossdecision_later_id'), ['later_id'], unique=False)

    op.create_table('crosslink',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('earlier_id', sa.Integer(), nullable=False),
    sa.Column('later_id', sa.Integer(), nullable=False),
    sa.Column('result', sa.JSON(), nullable=False),
    sa.Column('job_id', sa.Integer(), nullable=True),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['earlier_id'], ['procedure.id'], name=op.f('fk_crosslink_earlier_id_procedure'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['later_id'], ['procedure.id'], name=op.f('fk_crosslink_later_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_crosslink')),
    sa.UniqueConstraint('earlier_id', 'later_id', name=op.f('uq_crosslink_earlier_id')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('crosslink', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_crosslink_earlier_id'), ['earlier_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_crosslink_later_id'), ['later_id'], unique=False)

    op.create_table('patientprocedure',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('patient_id', sa.Integer(), nullable=False),
    sa.Column('procedure_id', sa.Integer(), nullable=False),
    sa.Column('linked_by', sa.Integer(), nullable=False),
    sa.Column('linked_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.ForeignKeyConstraint(['linked_by'], ['user.id'], name=op.f('fk_patientprocedure_linked_by_user')),
    sa.ForeignKeyConstraint(['patient_id'], ['patient.id'], name=op.f('fk_patientprocedure_patient_id_patient'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['procedure_id'], ['procedure.id'], name=op.f('fk_patientprocedure_procedure_id_procedure'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_patientprocedure')),
    sa.UniqueConstraint('procedure_id', name=op.f('uq_patientprocedure_procedure_id')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('patientprocedure', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_patientprocedure_patient_id'), ['patient_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('patientprocedure', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_patientprocedure_patient_id'))

    op.drop_table('patientprocedure')
    with op.batch_alter_table('crosslink', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_crosslink_later_id'))
        batch_op.drop_index(batch_op.f('ix_crosslink_earlier_id'))

    op.drop_table('crosslink')
    with op.batch_alter_table('crossdecision', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_crossdecision_later_id'))
        batch_op.drop_index(batch_op.f('ix_crossdecision_earlier_id'))

    op.drop_table('crossdecision')
    with op.batch_alter_table('patient', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_patient_key_hash'))

    op.drop_table('patient')

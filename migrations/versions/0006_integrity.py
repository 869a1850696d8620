"""integrity: ids never reused, procedure uid and soft delete, decision keys, server-side sessions,
login throttle

Revision ID: 0006_integrity
Revises: 0005_identity
Create Date: 2026-12-16 16:37:09.835600
"""
import re
import uuid
from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel
from alembic import op

revision: str = '0006_integrity'
down_revision: str | None = '0005_identity'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Tables with a surrogate integer id. SQLite reuses the highest id after a delete unless the table was
# created with AUTOINCREMENT, which only a rebuild can add (env.py turns foreign keys off around it, so
# that dropping the old copy cascades nothing). PostgreSQL sequences never reuse, so it skips this.
SURROGATE_ID_TABLES = ('user', 'procedure', 'job', 'audit_event', 'prompt', 'track', 'topology_run',
                       'revisit_event', 'local_cloud', 'identity_run', 'identity_pair', 'decision')


def _rebuild_with_autoincrement() -> None:
    if op.get_bind().dialect.name != 'sqlite':
        return
    for table in SURROGATE_ID_TABLES:
        with op.batch_alter_table(table, recreate='always', table_kwargs={'sqlite_autoincrement': True}):
            pass


def _backfill_procedure_uids() -> None:
    bind = op.get_bind()
    for (pid,) in bind.execute(sa.text('SELECT id FROM procedure')).all():
        bind.execute(sa.text('UPDATE procedure SET uid = :uid WHERE id = :id'), {'uid': uuid.uuid4().hex, 'id': pid})


def _backfill_decision_keys() -> None:
    """Decisions made before keys existed are bound to the tracks that carry their ids now (the best
    evidence of what was seen); a decision whose track is gone gets no key and reads as stale."""
    bind = op.get_bind()
    keys = {tid: f"{tid}:{'-' if prompt is None else prompt}:{first}-{last}"
            for tid, prompt, first, last in bind.execute(
                sa.text('SELECT id, prompt_id, first_frame, last_frame FROM track')).all()}
    for did, a, b in bind.execute(sa.text('SELECT id, a, b FROM decision')).all():
        bind.execute(sa.text('UPDATE decision SET a_key = :ak, b_key = :bk WHERE id = :id'),
                     {'ak': keys.get(a), 'bk': keys.get(b), 'id': did})


# Directories of an absolute path, as app/workers/runner.py strips them from new errors (a frozen copy:
# a migration must not change when the app does).
_SERVER_PATH = re.compile(r"""(?<![\w./\\])(?:[A-Za-z]:)?[/\\](?:[^\s'"/\\<>|:]+[/\\])+""")


def _clean_job_errors() -> None:
    """Errors stored before 0006 carry a traceback with server paths, shown to every role: keep the
    first line, without the paths (the logs have the rest)."""
    bind = op.get_bind()
    for jid, error in bind.execute(sa.text('SELECT id, error FROM job WHERE error IS NOT NULL')).all():
        line = next((part.strip() for part in error.splitlines() if part.strip()), '')
        clean = _SERVER_PATH.sub('', line)[:300]
        if clean != error:
            bind.execute(sa.text('UPDATE job SET error = :e WHERE id = :id'), {'e': clean, 'id': jid})


def upgrade() -> None:
    _clean_job_errors()
    op.create_table('login_failure',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.Column('email', sqlmodel.sql.sqltypes.AutoString(length=255), nullable=False),
    sa.Column('client', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_login_failure')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('login_failure', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_login_failure_at'), ['at'], unique=False)
        batch_op.create_index(batch_op.f('ix_login_failure_client'), ['client'], unique=False)
        batch_op.create_index(batch_op.f('ix_login_failure_email'), ['email'], unique=False)

    op.create_table('user_session',
    sa.Column('token_hash', sqlmodel.sql.sqltypes.AutoString(length=64), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('created_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.Column('expires_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=False),
    sa.Column('revoked_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True),
    sa.ForeignKeyConstraint(['user_id'], ['user.id'], name=op.f('fk_user_session_user_id_user'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('token_hash', name=op.f('pk_user_session'))
    )
    with op.batch_alter_table('user_session', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_user_session_user_id'), ['user_id'], unique=False)

    with op.batch_alter_table('decision', schema=None) as batch_op:
        batch_op.add_column(sa.Column('a_key', sqlmodel.sql.sqltypes.AutoString(length=80), nullable=True))
        batch_op.add_column(sa.Column('b_key', sqlmodel.sql.sqltypes.AutoString(length=80), nullable=True))
    _backfill_decision_keys()

    with op.batch_alter_table('procedure', schema=None) as batch_op:
        batch_op.add_column(sa.Column('uid', sqlmodel.sql.sqltypes.AutoString(length=32), nullable=True))
        batch_op.add_column(sa.Column('deleted_at', sqlmodel.sql.sqltypes.UTCDateTime(), nullable=True))
        batch_op.add_column(sa.Column('deleted_by', sa.Integer(), nullable=True))
    _backfill_procedure_uids()
    with op.batch_alter_table('procedure', schema=None) as batch_op:
        batch_op.alter_column('uid', existing_type=sqlmodel.sql.sqltypes.AutoString(length=32), nullable=False)
        batch_op.create_index(batch_op.f('ix_procedure_deleted_at'), ['deleted_at'], unique=False)
        batch_op.create_unique_constraint(batch_op.f('uq_procedure_uid'), ['uid'])
        batch_op.create_foreign_key(batch_op.f('fk_procedure_deleted_by_user'), 'user', ['deleted_by'], ['id'])
    # Last: a later batch operation on a table rebuilds it from reflection, which drops AUTOINCREMENT.
    _rebuild_with_autoincrement()


def downgrade() -> None:
    with op.batch_alter_table('procedure', schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f('fk_procedure_deleted_by_user'), type_='foreignkey')
        batch_op.drop_constraint(batch_op.f('uq_procedure_uid'), type_='unique')
        batch_op.drop_index(batch_op.f('ix_procedure_deleted_at'))
        batch_op.drop_column('deleted_by')
        batch_op.drop_column('deleted_at')
        batch_op.drop_column('uid')

    with op.batch_alter_table('decision', schema=None) as batch_op:
        batch_op.drop_column('b_key')
        batch_op.drop_column('a_key')

    with op.batch_alter_table('user_session', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_user_session_user_id'))
    op.drop_table('user_session')
    with op.batch_alter_table('login_failure', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_login_failure_email'))
        batch_op.drop_index(batch_op.f('ix_login_failure_client'))
        batch_op.drop_index(batch_op.f('ix_login_failure_at'))
    op.drop_table('login_failure')

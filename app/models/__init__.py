"""SQLModel tables and their Create/Public shapes, one module per layer. Alembic owns the schema:
importing this package registers every table on SQLModel.metadata for env.py."""

from app.models.core import (  # noqa: F401
    AuditEvent,
    Job,
    JobPublic,
    JobsPublic,
    JobStatus,
    LoginFailure,
    Procedure,
    ProcedurePublic,
    ProceduresPublic,
    ProcedureStatus,
    RegistryFrame,
    Role,
    User,
    UserCreate,
    UserPublic,
    UserSession,
    utcnow,
)
from app.models.corrections import CorrectionPublic, KeyframePublic, TrackCorrection, TrackKeyframe  # noqa: F401,E402
from app.models.identity import Decision, DecisionPublic, IdentityPair, IdentityRun  # noqa: F401,E402
from app.models.local3d import LocalCloudPublic, LocalCloudRow  # noqa: F401,E402
from app.models.patients import CrossDecision, CrossLink, Patient, PatientProcedure  # noqa: F401,E402
from app.models.proposals import ProposalPublic, SightingProposal  # noqa: F401,E402
from app.models.topology import NodePublic, RevisitEvent, TopologyPublic, TopologyRun, TopoNode  # noqa: F401,E402
from app.models.tracks import LesionPrompt, PromptPublic, Track, TrackFrameRow, TrackPublic  # noqa: F401,E402

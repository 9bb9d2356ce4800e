"""Persistent workspaces: one planning task each, stored in SQLite at ``settings.db_path`` or in
PostgreSQL at ``settings.db_url`` (:mod:`tapas_mcp.workspaces.postgres`; copying one into the other:
:mod:`tapas_mcp.workspaces.copy`, ``tapas-mcp db migrate``).

>>> store = WorkspaceStore(settings.db_path)          # doctest: +SKIP
>>> ws = store.create("blocks world")                  # doctest: +SKIP
>>> v = store.commit(ws.id, "domain", code, author="client", reason="first draft")  # doctest: +SKIP

See :mod:`tapas_mcp.workspaces.store` for the durability / concurrency guarantees.
"""

from tapas_mcp.workspaces.models import (
    ARTIFACT_KINDS,
    CODE_KINDS,
    PDDL_KINDS,
    ArtifactKind,
    ArtifactVersion,
    BuildRecord,
    CallRecord,
    DomainLink,
    SharedDomainInfo,
    SharedDomainVersion,
    PlanOrigin,
    PlanRecord,
    WorkspaceInfo,
    WorkspaceSource,
    WorkspaceState,
)
from tapas_mcp.workspaces.domains import DOMAIN_NAME_RE, validate_domain_name
from tapas_mcp.workspaces.store import (
    DEFAULT_OWNER,
    SCHEMA_VERSION,
    WORKSPACE_ID_RE,
    WorkspaceStore,
    new_workspace_id,
    sha256_text,
    unified_diff,
    validate_kind,
    validate_owner,
    validate_workspace_id,
)

__all__ = [
    "WorkspaceStore",
    "WorkspaceInfo",
    "ArtifactVersion",
    "BuildRecord",
    "PlanRecord",
    "CallRecord",
    "WorkspaceState",
    "ArtifactKind",
    "ARTIFACT_KINDS",
    "CODE_KINDS",
    "PDDL_KINDS",
    "PlanOrigin",
    "WorkspaceSource",
    "SCHEMA_VERSION",
    "WORKSPACE_ID_RE",
    "new_workspace_id",
    "validate_workspace_id",
    "validate_kind",
    "validate_owner",
    "DEFAULT_OWNER",
    "sha256_text",
    "unified_diff",
    "DomainLink",
    "SharedDomainVersion",
    "SharedDomainInfo",
    "DOMAIN_NAME_RE",
    "validate_domain_name",
]

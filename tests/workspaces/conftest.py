"""Fixtures for the workspace store tests: one suite, run on both backends.

``store`` is parametrized: ``sqlite`` (a file under the test's TAPAS_HOME) and ``postgres`` (a
fresh schema per test in the server ``TAPAS_TEST_PG_URL`` names; ``deploy/pg.sh start`` prints one).
Without that variable the postgres runs are skipped with the reason, except under CI (``CI`` set),
where they fail: CI cannot skip them silently. ``sqlite_store`` is for the tests that look into the
SQLite file itself.
"""

from __future__ import annotations

import os
import secrets
import sys
from pathlib import Path
from urllib.parse import quote

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # the package may not be installed in the venv (plain `pytest` run)
    sys.path.insert(0, str(REPO))

from tapas_mcp.config import load_settings  # noqa: E402
from tapas_mcp.workspaces import WorkspaceStore  # noqa: E402

PG_ENV = "TAPAS_TEST_PG_URL"


def pg_base_url() -> str:
    """The test server's URL, or skip (fail under CI) when there is none."""
    url = os.environ.get(PG_ENV, "")
    if not url:
        if os.environ.get("CI"):
            pytest.fail(f"{PG_ENV} is unset under CI: .ci/run starts PostgreSQL (deploy/pg.sh) and exports it",
                        pytrace=False)
        pytest.skip(f"PostgreSQL tests need {PG_ENV} (run `deploy/pg.sh start` and export the line it prints)")
    try:
        import psycopg  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("psycopg is not installed under CI (the lock includes the postgres extra)", pytrace=False)
        pytest.skip("PostgreSQL tests need psycopg (pip install -e '.[postgres]')")
    return url


def with_schema(url: str, schema: str) -> str:
    """``url`` with the connection's search_path set to ``schema``."""
    sep = "&" if "?" in url else "?"
    return f"{url}{sep}options={quote('-csearch_path=' + schema)}"


@pytest.fixture()
def pg_url():
    """A URL on a fresh, empty schema (dropped after the test)."""
    base = pg_base_url()  # skips (or fails under CI) first
    import psycopg

    schema = "t_" + secrets.token_hex(6)
    with psycopg.connect(base, autocommit=True) as admin:
        admin.execute(f"CREATE SCHEMA {schema}")
    try:
        yield with_schema(base, schema)
    finally:
        with psycopg.connect(base, autocommit=True) as admin:
            admin.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tapas_home):
    if request.param == "sqlite":
        s = WorkspaceStore(load_settings().db_path)
    else:
        s = WorkspaceStore(request.getfixturevalue("pg_url"))
    yield s
    s.close()


@pytest.fixture()
def sqlite_store(tapas_home):
    s = WorkspaceStore(load_settings().db_path)
    yield s
    s.close()

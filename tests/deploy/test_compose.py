"""deploy/compose.yaml agrees with deploy/local.sh (the compose file cannot run here: no container
engine), and local.sh's failure paths: a part that cannot start is named with its log, and
nothing is left running."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
LOCAL_SH = (DEPLOY / "local.sh").read_text()


def _compose() -> dict:
    return yaml.safe_load((DEPLOY / "compose.yaml").read_text())


def _replica_env_names_of_local_sh() -> set[str]:
    """The TAPAS_* names local.sh gives every replica (its `spawn "replica-$i"` command)."""
    block = LOCAL_SH[LOCAL_SH.index('spawn "replica-$i"'):]
    block = block[:block.index("serve --http --stateless")]
    return set(re.findall(r"\b(TAPAS_[A-Z_]+)=", block))


def test_compose_has_the_parts_of_local_sh():
    services = _compose()["services"]
    assert {"postgres", "chroma", "haproxy"} <= set(services)
    replicas = sorted(s for s in services if s.startswith("replica"))
    assert replicas == ["replica1", "replica2"]
    assert services["haproxy"]["image"].startswith("haproxy:")
    assert services["chroma"]["image"].startswith("chromadb/chroma:")
    assert services["postgres"]["image"].startswith("postgres:")


def test_replicas_get_the_same_settings_as_local_sh():
    services = _compose()["services"]
    local = _replica_env_names_of_local_sh()
    assert local == {"TAPAS_HOME", "TAPAS_DB_URL", "TAPAS_HTTP_STATE_KEY", "TAPAS_HTTP_TOKEN", "TAPAS_CHROMA_URL"}
    pg = services["postgres"]["environment"]
    for name in ("replica1", "replica2"):
        svc = services[name]
        env = svc["environment"]
        # the same names as local.sh, plus the Host name HAProxy uses for it (local.sh: an IP address)
        assert set(env) - {"TAPAS_HTTP_ALLOWED_HOSTS", "TAPAS_SANDBOX_MODE"} == local, env
        assert env["TAPAS_HTTP_ALLOWED_HOSTS"] == name
        assert svc["command"][:3] == ["serve", "--http", "--stateless"] and "--port" in svc["command"]
        port = svc["command"][svc["command"].index("--port") + 1]
        assert f"server {name}:{port} {name}:{port} check" in (DEPLOY / "haproxy-servers.cfg").read_text()
        url = re.match(r"postgresql://(\w+):\$\{TAPAS_PG_PASSWORD[^}]*\}@postgres:5432/(\w+)$", env["TAPAS_DB_URL"])
        assert url and url.groups() == (pg["POSTGRES_USER"], pg["POSTGRES_DB"]), env["TAPAS_DB_URL"]
        assert env["TAPAS_CHROMA_URL"] == "http://chroma:8000"
        assert svc["build"]["dockerfile"] == "deploy/Dockerfile"


def test_haproxy_uses_the_same_config_and_variables_as_local_sh():
    svc = _compose()["services"]["haproxy"]
    cfg = (DEPLOY / "haproxy.cfg").read_text()
    wanted = set(re.findall(r"\$\{(\w+)\}", cfg))
    assert wanted == {"TAPAS_LB_BIND", "TAPAS_LB_STATS_BIND", "TAPAS_HTTP_TOKEN"}
    assert set(svc["environment"]) == wanted
    assert all(f"{name}=" in LOCAL_SH for name in wanted)  # local.sh exports the same ones
    assert "./haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro" in svc["volumes"]
    assert '-f "$HERE/haproxy.cfg"' in LOCAL_SH
    bind_port = svc["environment"]["TAPAS_LB_BIND"].rsplit(":", 1)[1]
    assert any(p.endswith(f":{bind_port}:{bind_port}") for p in svc["ports"])


def test_the_dockerfile_installs_the_lock_then_the_wheel():
    text = (DEPLOY / "Dockerfile").read_text()
    assert "pip install --no-cache-dir -r /tmp/requirements.lock" in text
    assert "pip wheel" in text and "--no-deps /wheels/*.whl" in text
    assert text.index("requirements.lock") < text.index("/wheels/*.whl")


@pytest.mark.skipif(shutil.which("haproxy") is None, reason="haproxy is not installed")
def test_the_haproxy_config_is_valid(tmp_path):
    env = {**os.environ, "TAPAS_LB_BIND": "127.0.0.1:1", "TAPAS_LB_STATS_BIND": "127.0.0.1:2", "TAPAS_HTTP_TOKEN": "t"}
    out = subprocess.run(["haproxy", "-c", "-f", str(DEPLOY / "haproxy.cfg"), "-f", str(DEPLOY / "haproxy-servers.cfg")],
                         env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr


def _sh(*args: str, env: dict[str, str] | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(DEPLOY / "local.sh"), *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "TAPAS_PYTHON": sys.executable, **(env or {})}, stdin=subprocess.DEVNULL)


def test_usage_and_run_dir_errors(tmp_path):
    assert _sh().returncode == 2
    out = _sh("down", str(tmp_path))
    assert out.returncode == 1 and "not a run dir made by deploy/local.sh up" in out.stderr and tmp_path.exists()
    gone = _sh("down", str(tmp_path / "gone"))
    assert gone.returncode == 0 and "gone already" in gone.stderr
    assert _sh("kill-replica", "x", str(tmp_path)).returncode == 1


@pytest.mark.skipif(not (shutil.which("haproxy") and any(Path("/usr/lib/postgresql").glob("*/bin/initdb"))),
                    reason="needs haproxy and PostgreSQL installed")
def test_a_replica_that_cannot_start_is_named_and_nothing_is_left(tmp_path):
    bad = tmp_path / "bad.env"
    bad.write_text("TAPAS_AGENT_TAU=7\n")  # an invalid setting: replica 2 refuses to start
    run = tmp_path / "run"
    out = _sh("up", env={"TAPAS_DEPLOY_ENV_2": str(bad), "TAPAS_DEPLOY_DIR": str(run)})
    assert out.returncode == 1, out.stdout
    assert out.stdout == ""  # no endpoint lines
    assert "replica 2: exited before it answered" in out.stderr and "agent_tau" in out.stderr.lower(), out.stderr
    assert not run.exists()
    ps = subprocess.run(["ps", "-eo", "args="], capture_output=True, text=True).stdout
    assert str(run) not in ps

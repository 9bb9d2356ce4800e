"""CLI entry points: --help everywhere, python -m works, bad settings fail cleanly."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tapas_mcp.cli import build_parser
from tapas_mcp.config import load_settings
from tapas_mcp.errors import ConfigError


@pytest.mark.parametrize("argv", [["--help"], ["serve", "--help"], ["demo", "--help"], ["index", "--help"]])
def test_help(argv):
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", *argv], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert "usage:" in out.stdout


@pytest.mark.parametrize("name", ["llmp", "report", "adapt", "startup", "system", "reliability", "hostile"])
def test_every_benchmark_has_help(name):
    """`tapas-mcp bench NAME --help` reaches the benchmark's own parser (options are passed through)."""
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "bench", name, "--help"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and name in out.stdout


def test_unknown_benchmark_is_a_usage_error():
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "bench", "nope"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "invalid choice" in out.stderr


@pytest.mark.parametrize("name", ["system", "reliability", "hostile"])
def test_harness_benchmark_without_the_harness_says_so(name, monkeypatch, capsys):
    """A wheel install has no tapas_bench: the harness benchmarks answer a clear error, not a traceback."""
    from tapas_mcp.cli import main

    for mod in ("tapas_bench", f"tapas_bench.{name}"):  # importing them now fails as when absent
        monkeypatch.setitem(sys.modules, mod, None)
    assert main(["bench", name, "--help"]) == 2
    err = capsys.readouterr().err
    assert "test harness (tapas_bench) is not installed" in err and "source checkout" in err


def test_without_installed_commands_bench_is_a_clear_error(monkeypatch, capsys):
    """`bench` comes from the entry-point group tapas_mcp.commands (the CLI does not import the
    benchmarks): with nothing registered (a checkout not reinstalled) it says what to do."""
    import importlib.metadata

    from tapas_mcp.cli import COMMANDS_GROUP, main

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [])
    assert main(["bench", "llmp", "--help"]) == 2
    err = capsys.readouterr().err
    assert f"entry-point group {COMMANDS_GROUP!r} is empty" in err and "pip install --no-deps -e ." in err


def test_built_in_commands_do_not_look_up_installed_ones(monkeypatch):
    import importlib.metadata

    from tapas_mcp.cli import build_parser, main

    def boom(**kw):
        raise AssertionError("entry points looked up")

    monkeypatch.setattr(importlib.metadata, "entry_points", boom)
    with pytest.raises(SystemExit) as exc:
        main(["config", "--help"])
    assert exc.value.code == 0
    assert build_parser(extensions=False).extensions == []


def test_a_broken_installed_command_does_not_break_the_cli(monkeypatch, capsys):
    import importlib.metadata

    from tapas_mcp.cli import build_parser

    class Broken:
        name, value = "broken", "nowhere:register"

        def load(self):
            raise ImportError("no module named nowhere")

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [Broken()])
    parser = build_parser()
    assert parser.extensions == [] and "not loaded: ImportError" in capsys.readouterr().err
    assert parser.parse_args(["config"]).command == "config"


def test_bare_command_means_stdio_serve():
    args = build_parser().parse_args([])
    assert args.command is None  # main() maps this to "serve" over stdio


def test_bad_setting_is_a_clear_error(tmp_path):
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")},
           "TAPAS_HOME": str(tmp_path), "TAPAS_SANDBOX_MODE": "lax"}
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "serve"], capture_output=True, text=True,
                         timeout=60, env=env, stdin=subprocess.DEVNULL)
    assert out.returncode == 2
    assert "TAPAS_SANDBOX_MODE" in out.stderr and out.stdout == ""


def test_settings_layering(tmp_path):
    (tmp_path / "config.toml").write_text("sandbox_wall_s = 7.5\nmax_concurrency = 3\n")
    s = load_settings(env={"TAPAS_HOME": str(tmp_path), "TAPAS_MAX_CONCURRENCY": "9"})
    assert s.sandbox_wall_s == 7.5 and s.max_concurrency == 9 and s.home == tmp_path
    with pytest.raises(ConfigError):
        load_settings(env={"TAPAS_HOME": str(tmp_path), "TAPAS_SANDBOX_CPU_S": "-1"})
    (tmp_path / "config.toml").write_text("no_such_key = 1\n")
    with pytest.raises(ConfigError):
        load_settings(env={"TAPAS_HOME": str(tmp_path)})


def test_index_command_builds_the_retrieval_index(tmp_path):
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}, "TAPAS_HOME": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "index"], capture_output=True, text=True,
                         timeout=600, env=env, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "%]" in out.stderr  # progress on stderr
    assert (tmp_path / "rag").is_dir()

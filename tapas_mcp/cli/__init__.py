"""Command line: ``tapas-mcp [serve [--http ...]] | config | demo | index | gc --older-than D | db migrate``,
and the commands installed packages add (:data:`COMMANDS_GROUP`: the benchmarks add ``bench NAME``).

Run bare, ``tapas-mcp`` serves MCP over stdio (so client configs stay one line). In stdio mode
nothing but protocol bytes reaches stdout: logs go to stderr, and the SDK diverts fd 1 to stderr
while serving (C extensions and planners included); planner and sandbox processes never inherit
the protocol stream.

The imports of the package's own modules stay inside the commands that need them (each names its
cost): ``tapas-mcp --help`` loads argparse, not pydantic, the mcp SDK or Unified Planning.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

__all__ = ["main", "build_parser", "COMMANDS_GROUP", "BUILTIN_COMMANDS"]

#: the entry-point group through which an installed package adds a command: ``NAME = "module:register"``;
#: ``register(subparsers)`` adds the ``NAME`` parser and sets its default ``run`` (``args -> exit code``)
COMMANDS_GROUP = "tapas_mcp.commands"
BUILTIN_COMMANDS = ("serve", "config", "demo", "index", "gc", "db")


def _log_level() -> str:
    """The ``log`` setting (``TAPAS_LOG``), or ``warning`` while the settings do not load (the
    command that needs them reports why)."""
    # lazy: config loads pydantic (~100 ms), kept off --help
    from tapas_mcp.config import load_settings
    from tapas_mcp.errors import TapasError

    try:
        return load_settings().log
    except TapasError:
        return "warning"


def _setup_logging(verbose: bool) -> None:
    level = "debug" if verbose else _log_level()
    logging.basicConfig(
        level={"debug": logging.DEBUG, "info": logging.INFO}.get(level, logging.WARNING),
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def build_parser(*, extensions: bool = True) -> argparse.ArgumentParser:
    """The CLI's parser; ``extensions``: with the commands of :data:`COMMANDS_GROUP` (their names in
    ``parser.extensions``)."""
    parser = argparse.ArgumentParser(
        prog="tapas-mcp",
        description="TAPAS-MCP: natural-language tasks -> verified symbolic plans (Unified Planning), as an MCP server.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging (to stderr)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    serve = sub.add_parser("serve", help="run the MCP server (stdio by default)",
                           description="Run the MCP server. Default transport: stdio.")
    serve.add_argument("--http", action="store_true", help="serve streamable HTTP instead of stdio")
    serve.add_argument("--host", default=None, help="HTTP bind address (default: setting http_host, 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="HTTP port (default: setting http_port, 8765)")
    serve.add_argument("--token", default=None,
                       help="bearer token required on every HTTP request (default: setting http_token, "
                            "$TAPAS_HTTP_TOKEN); mandatory for non-loopback binds")
    serve.add_argument("--tokens", default=None, metavar="PATH",
                       help="file of per-client tokens ('owner token' lines or JSON {owner: token}; default: "
                            "setting http_tokens, $TAPAS_HTTP_TOKENS): each client sees only its owner's workspaces")
    serve.add_argument("--allowed-host", action="append", default=None, metavar="NAME",
                       help="a host name or address clients use in the URL (repeatable; replaces setting "
                            "http_allowed_hosts): needed behind --host 0.0.0.0")
    serve.add_argument("--stateless", action="store_true", default=None,
                       help="stateless streamable HTTP (no sessions; replicas over one store; default: setting "
                            "http_stateless); needs TAPAS_HTTP_STATE_KEY shared by the replicas")
    serve.add_argument("--home", default=None, help="data directory (default: $TAPAS_HOME or the user data dir)")

    config = sub.add_parser("config", help="print the effective settings and where each came from",
                            description="Print every setting with its effective value and its source "
                                        "(default, file, env, override); secrets are shown as ***. "
                                        "Exit 2 when the configuration is invalid.")
    config.add_argument("--home", default=None, help="data directory (default: $TAPAS_HOME or the user data dir)")
    config.add_argument("--json", action="store_true", help="print JSON (a list of {key, value, source, env, doc})")

    demo = sub.add_parser("demo", help="scripted MCP session: author, solve and validate the Figure 1 tower",
                          description="Start the real server over stdio with a real MCP client, author a "
                                      "colour+size blocksworld in client-authored mode, solve it (integer sizes: "
                                      "Fast Downward on the bounded-integer compilation), validate and print the plan.")
    demo.add_argument("--home", default=None, help="data directory for the demo (default: a fresh temp dir)")
    demo.add_argument("--storyboard", default=None, metavar="PATH",
                      help="where to write the execution storyboard PNG (default: in --home, or "
                           "a new <tmp>/tapas-demo-storyboard-*.png when the demo runs in a temp dir; a symbolic link is refused)")

    index = sub.add_parser("index", help="build the UP documentation index for the debugger (else built at first use)",
                           description="Build (or, with --force, rebuild) the retrieval index over the installed "
                                       "Unified Planning documentation and the project's cookbook, under TAPAS_HOME. "
                                       "Progress goes to stderr.")
    index.add_argument("--force", action="store_true", help="rebuild even when the index is current")

    gc = sub.add_parser("gc", help="delete workspaces idle for longer than a duration",
                        description="Delete the workspaces not updated for --older-than (e.g. 30d, 12h, 1d12h), "
                                    "by default only those without an accepted version (abandoned first attempts, "
                                    "unanswered questions); --include-accepted deletes the others too. A workspace "
                                    "with a running execute_plan is skipped. Storyboard folders of deleted "
                                    "workspaces go too. Procedural memories are kept.")
    gc.add_argument("--older-than", required=True, metavar="DURATION", help="idle time: 30s, 15m, 12h, 7d, 2w")
    gc.add_argument("--include-accepted", action="store_true", help="also delete workspaces with accepted versions")
    gc.add_argument("--dry-run", action="store_true", help="list what would be deleted, delete nothing")
    gc.add_argument("--json", action="store_true", help="print the report as JSON")
    gc.add_argument("--home", default=None, help="data directory (default: $TAPAS_HOME or the user data dir)")

    db = sub.add_parser("db", help="workspace database tools: migrate a SQLite home into PostgreSQL")
    db_sub = db.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    migrate = db_sub.add_parser(
        "migrate", help="copy every workspace, version, plan, log line and shared domain, verified",
        description="Copy a workspace store into another one in one transaction: every table, ids kept; row "
                    "counts and SHA-256 per table are compared before it commits (a difference rolls it back). "
                    "A target that holds data is refused unless --force (which replaces it). The source is "
                    "only read (an older SQLite schema is migrated first, as any start would).")
    migrate.add_argument("--from", dest="source", required=True, metavar="sqlite:PATH",
                         help="the source: sqlite:PATH (e.g. sqlite:~/.local/share/tapas-mcp/workspaces.sqlite3) "
                              "or a postgresql:// URL")
    migrate.add_argument("--to", dest="target", default=None, metavar="postgresql://...",
                         help="the target URL (default: setting db_url, $TAPAS_DB_URL)")
    migrate.add_argument("--force", action="store_true", help="replace what the target holds")
    migrate.add_argument("--json", action="store_true", help="print the report as JSON")

    parser.extensions = _add_extensions(sub) if extensions else []
    return parser


def _add_extensions(sub: argparse._SubParsersAction) -> list[str]:
    """Let every entry point of :data:`COMMANDS_GROUP` add its command; a broken one is reported
    on stderr and skipped (the built-in commands still work)."""
    from importlib.metadata import entry_points  # lazy: importlib.metadata costs ~30 ms; not for built-ins

    names: list[str] = []
    for ep in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        if ep.name in BUILTIN_COMMANDS or ep.name in names:
            continue
        try:
            ep.load()(sub)
        except Exception as exc:  # an extension's bug must not take the CLI down
            print(f"tapas-mcp: command {ep.name!r} ({ep.value}) not loaded: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            continue
        names.append(ep.name)
    return names


def _command(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    named = _command(argv)
    # the installed commands are looked up only when they can matter: a command not built in, or --help
    wanted = named not in BUILTIN_COMMANDS if named else any(a in ("-h", "--help") for a in argv)
    parser = build_parser(extensions=wanted)
    if named and named not in BUILTIN_COMMANDS and not parser.extensions:
        print(f"tapas-mcp: no command {named!r}: the commands are {', '.join(BUILTIN_COMMANDS)}, and no installed "
              f"package adds any (entry-point group {COMMANDS_GROUP!r} is empty).\nhint: in a source checkout, "
              "install it again (pip install --no-deps -e .) so its commands are registered", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    _setup_logging(args.verbose)
    run = getattr(args, "run", None)
    if run is not None:  # a command an installed package added
        return int(run(args) or 0)
    command = args.command or "serve"
    if command == "serve":
        return _serve(args)
    if command == "config":
        return _config(args)
    if command == "demo":
        from tapas_mcp.cli.demo import run_demo  # lazy: only for demo

        return run_demo(home=args.home, storyboard=args.storyboard)
    if command == "index":
        # lazy: config loads pydantic, the index numpy and its corpus
        from tapas_mcp.config import load_settings
        from tapas_mcp.rag.index import main as index_main

        return index_main(["--force"] if args.force else [], load_settings())
    if command == "gc":
        return _gc(args)
    if command == "db":
        return _db_migrate(args)
    parser.error(f"unknown command {command}")  # pragma: no cover
    return 2


def _db_target(text: str, *, source: bool) -> str:
    """``sqlite:PATH`` (or a plain path) as a path; a ``postgresql://`` URL as it is."""
    # lazy: errors and workspaces load pydantic (~100 ms), kept off --help
    from tapas_mcp.errors import ConfigError, NotFound
    from tapas_mcp.workspaces.backend import is_postgres_url

    if is_postgres_url(text):
        return text
    if "://" in text or (not source):
        raise ConfigError(f"{'--from' if source else '--to'} must be " + ("sqlite:PATH or " if source else "")
                          + f"a postgresql:// URL, not {text.split('://', 1)[0] + '://…' if '://' in text else text!r}",
                          hint="e.g. --to postgresql://USER:PASSWORD@HOST:5432/DB")
    path = os.path.expanduser(text[len("sqlite:"):] if text.startswith("sqlite:") else text)
    if not os.path.isfile(path):
        raise NotFound(f"no SQLite workspace database at {path}",
                       hint="the file is $TAPAS_HOME/workspaces.sqlite3 (tapas-mcp config shows home)")
    return path


def _db_migrate(args: argparse.Namespace) -> int:
    # lazy: config and workspaces load pydantic (~100 ms), kept off --help
    from tapas_mcp.config import load_settings
    from tapas_mcp.errors import ConfigError, TapasError
    from tapas_mcp.workspaces import WorkspaceStore
    from tapas_mcp.workspaces.copy import copy_store

    try:
        target_text = args.target or load_settings().db_url
        if not target_text:
            raise ConfigError("no target: pass --to postgresql://… or set db_url (TAPAS_DB_URL)")
        source_path, target_url = _db_target(args.source, source=True), _db_target(target_text, source=False)
        with WorkspaceStore(source_path) as source, WorkspaceStore(target_url) as target:
            report = copy_store(source, target, force=args.force)
    except TapasError as exc:
        print(f"tapas-mcp db migrate: [{exc.code}] {exc.message}" + (f"\nhint: {exc.hint}" if exc.hint else ""),
              file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(f"copied {report['from']} -> {report['to']} in {report['elapsed_s']} s"
          + (" (replaced what the target held)" if report["replaced"] else ""))
    for table, t in report["tables"].items():
        print(f"  {table:<20} {t['rows']:>8} rows  sha256 {t['sha256'][:16]}  verified")
    return 0


def _config(args: argparse.Namespace) -> int:
    # lazy: config loads pydantic (~100 ms), kept off --help
    from tapas_mcp.config import describe_settings, load_settings
    from tapas_mcp.errors import TapasError

    try:
        settings = load_settings(**({"home": args.home} if args.home else {}))
    except TapasError as exc:
        print(f"tapas-mcp: {exc.message}" + (f"\nhint: {exc.hint}" if exc.hint else ""), file=sys.stderr)
        return 2
    rows = describe_settings(settings)
    if args.json:
        print(json.dumps({"config_file": str(settings.config_file), "config_file_found": settings.config_file.is_file(),
                          "settings": rows}, indent=1))
        return 0
    found = "found" if settings.config_file and settings.config_file.is_file() else "not found"
    print(f"# config file: {settings.config_file} ({found})")
    width = max(len(r["key"]) for r in rows)
    for r in rows:
        value = "unset" if r["value"] is None else json.dumps(r["value"]) if isinstance(r["value"], str) else r["value"]
        print(f"{r['key']:<{width}}  {str(value):<28}  {r['source']:<8}  {r['env']}")
    return 0


def _gc(args: argparse.Namespace) -> int:
    # lazy: config, ops and workspaces load pydantic and httpx (~250 ms), kept off --help
    from tapas_mcp.config import load_settings
    from tapas_mcp.errors import TapasError
    from tapas_mcp.ops.workspace_ops import gc, parse_duration
    from tapas_mcp.workspaces import WorkspaceStore

    try:
        seconds = parse_duration(args.older_than)
        settings = load_settings(**({"home": args.home} if args.home else {}))
        if not settings.db_url and not settings.db_path.exists():
            print(f"tapas-mcp gc: no workspace database at {settings.db_path}; nothing to do", file=sys.stderr)
            return 0
        with WorkspaceStore.from_settings(settings) as store:
            report = gc(store, settings.home, seconds, include_accepted=args.include_accepted, dry_run=args.dry_run)
    except TapasError as exc:
        print(f"tapas-mcp gc: {exc.message}" + (f"\nhint: {exc.hint}" if exc.hint else ""), file=sys.stderr)
        return 2
    if args.json:
        print(report.model_dump_json(indent=1))
        return 0
    for e in report.entries:
        versions = ", ".join(f"{k} v{v}" for k, v in e.versions.items()) or "no versions"
        print(f"{e.result:<12} {e.id}  updated {e.updated_at[:19]}  {versions}" + (f"  {e.title!r}" if e.title else "")
              + (f"  ({e.reason})" if e.reason else ""))
    for ws in report.orphan_storyboards:
        print(f"{'would remove' if report.dry_run else 'removed':<12} storyboards/{ws} (its workspace no longer exists)")
    done = sum(e.result in ("deleted", "would_delete") for e in report.entries)
    print(f"# {done} workspace(s) {'would be deleted' if report.dry_run else 'deleted'}, "
          f"{sum(e.result == 'skipped' for e in report.entries)} skipped (idle since before {report.cutoff[:19]}"
          f"{'' if report.include_accepted else ', without accepted versions'})", file=sys.stderr)
    return 0


def _serve(args: argparse.Namespace) -> int:
    # lazy: config loads pydantic (~100 ms), kept off --help
    from tapas_mcp.config import load_settings
    from tapas_mcp.errors import ConfigError, TapasError

    try:
        overrides: dict = {"home": args.home} if getattr(args, "home", None) else {}
        if getattr(args, "allowed_host", None):
            overrides["http_allowed_hosts"] = tuple(args.allowed_host)
        settings = load_settings(**overrides)
        if getattr(args, "stateless", None) and not getattr(args, "http", False):
            raise ConfigError("--stateless is an HTTP mode", hint="add --http (stdio has no replicas)")
        if getattr(args, "tokens", None) and not getattr(args, "http", False):
            raise ConfigError("--tokens is an HTTP mode", hint="add --http (stdio has one client, the default owner)")
        if getattr(args, "http", False):
            from tapas_mcp.server.http import require_state_key, require_token, token_owners  # lazy: HTTP only

            http = settings.http
            token = args.token or (http.token.get_secret_value() if http.token else None) or None
            tokens_file = args.tokens or http.tokens
            if tokens_file:  # {token: owner}: the file's and the shared token (the default owner's)
                token = token_owners(token, tokens_file)
            host = args.host or http.host
            stateless = bool(args.stateless or http.stateless)
            require_token(host, token)  # before importing mcp and the server: a refusal is immediate
            require_state_key(stateless, http.state_key.get_secret_value() if http.state_key else None)

        from tapas_mcp.server import build_server  # lazy: the mcp SDK and the server (~500 ms)

        server = build_server(settings, warm=True, lazy_tools=not getattr(args, "http", False))
        if getattr(args, "http", False):
            from tapas_mcp.server.http import serve_http  # lazy: HTTP only

            def announce(url: str) -> None:  # stderr: the URL a client config needs
                print(f"tapas-mcp: serving MCP (streamable HTTP) at {url}"
                      + ("  (every request needs 'Authorization: Bearer <token>')" if token else ""),
                      file=sys.stderr, flush=True)

            serve_http(server, host, args.port or http.port, token, announce=announce,
                       allowed_hosts=http.allowed_hosts, stateless=stateless)
        else:
            server.run("stdio")
    except TapasError as exc:
        print(f"tapas-mcp: {exc.message}" + (f"\nhint: {exc.hint}" if exc.hint else ""), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        return 130
    return 0

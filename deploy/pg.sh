#!/usr/bin/env bash
# A throw-away PostgreSQL for tests and CI (the seed of issue 24's deploy/local.sh).
#
#   deploy/pg.sh start        installs Debian's postgresql if it is missing (as root), initdb into a
#                             temp dir as an unprivileged user, starts postgres on a free loopback
#                             port (unix socket in the temp dir), creates role+database `tapas`,
#                             and prints two lines:
#                               TAPAS_TEST_PG_URL=postgresql://tapas:PASSWORD@127.0.0.1:PORT/tapas
#                               TAPAS_PG_DIR=/tmp/tapas-pg.XXXXXX
#   deploy/pg.sh stop DIR     stops that server (fast, then immediate, then SIGKILL) and removes DIR
#
# Whatever part cannot start, it says which and why (the server log's tail included) on stderr
# and exits non-zero, leaving nothing running.
set -euo pipefail

say() { echo "pg.sh: $*" >&2; }
die() { say "$*"; exit 1; }

bindir() {
  local d
  for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
    [ -x "$d/initdb" ] && [ -x "$d/postgres" ] && [ -x "$d/pg_ctl" ] && { echo "$d"; return 0; }
  done
  if command -v initdb >/dev/null && command -v pg_ctl >/dev/null && command -v postgres >/dev/null; then
    dirname "$(command -v initdb)"; return 0
  fi
  return 1
}

as_owner() {  # run a command as the server's unprivileged owner
  if [ "$(id -u)" -eq 0 ]; then runuser -u "$OWNER" -- "$@"; else "$@"; fi
}

start() {
  local bin
  if ! bin=$(bindir); then
    if [ "$(id -u)" -ne 0 ]; then
      die "postgresql: not installed and not root to install it (apt-get install postgresql, or put initdb/pg_ctl/postgres on PATH)"
    fi
    say "postgresql: not installed; apt-get install -y -qq postgresql"
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; }; then
      die "postgresql: apt-get install postgresql failed (see above)"
    fi
    bin=$(bindir) || die "postgresql: installed, but no initdb/pg_ctl/postgres under /usr/lib/postgresql/*/bin"
  fi
  OWNER=$(id -un)
  if [ "$(id -u)" -eq 0 ]; then  # postgres refuses to run as root
    if id postgres >/dev/null 2>&1; then OWNER=postgres
    else
      id tapas-pg >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin tapas-pg \
        || die "user: no 'postgres' user and useradd tapas-pg failed"
      OWNER=tapas-pg
    fi
  fi
  local dir port pw
  dir=$(mktemp -d "${TMPDIR:-/tmp}/tapas-pg.XXXXXX") || die "temp dir: cannot create one under ${TMPDIR:-/tmp}"
  chmod 700 "$dir"
  mkdir -p "$dir/data" "$dir/sock"
  [ "$(id -u)" -eq 0 ] && chown -R "$OWNER" "$dir"
  trap 'say "start failed; cleaning up $dir"; stop "$dir" >/dev/null 2>&1 || true' ERR
  pw=$(head -c 18 /dev/urandom | od -An -tx1 | tr -d ' \n')
  printf '%s\n' "$pw" >"$dir/pw"
  [ "$(id -u)" -eq 0 ] && chown "$OWNER" "$dir/pw"
  if ! as_owner "$bin/initdb" -D "$dir/data" -U postgres --auth-local=trust --auth-host=scram-sha-256 \
      --encoding=UTF8 --no-locale >"$dir/initdb.log" 2>&1; then
    tail -n 20 "$dir/initdb.log" >&2
    trap - ERR; stop "$dir" >/dev/null 2>&1 || true
    die "initdb: failed as user $OWNER in $dir/data (its log above)"
  fi
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])' 2>/dev/null) \
    || port=$((20000 + RANDOM % 20000))
  if ! as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 -o \
      "-h 127.0.0.1 -p $port -k $dir/sock -c max_connections=200 -c shared_buffers=32MB" start >/dev/null; then
    tail -n 20 "$dir/server.log" >&2 || true
    trap - ERR; stop "$dir" >/dev/null 2>&1 || true
    die "postgres: did not start on 127.0.0.1:$port (the server log's tail above)"
  fi
  if ! as_owner "$bin/../bin/psql" -X -q -v ON_ERROR_STOP=1 -h "$dir/sock" -p "$port" -U postgres -d postgres \
      -c "CREATE ROLE tapas LOGIN PASSWORD '$pw'" -c "CREATE DATABASE tapas OWNER tapas" >/dev/null 2>"$dir/psql.log"; then
    cat "$dir/psql.log" >&2
    trap - ERR; stop "$dir" >/dev/null 2>&1 || true
    die "psql: could not create role and database 'tapas'"
  fi
  trap - ERR
  echo "TAPAS_TEST_PG_URL=postgresql://tapas:$pw@127.0.0.1:$port/tapas"
  echo "TAPAS_PG_DIR=$dir"
}

stop() {
  local dir=${1:-}
  [ -n "$dir" ] || die "usage: deploy/pg.sh stop DIR (the TAPAS_PG_DIR that start printed)"
  case "$dir" in */tapas-pg.*) ;; *) die "stop: $dir is not a directory made by deploy/pg.sh start";; esac
  [ -d "$dir" ] || { say "stop: $dir is gone already"; return 0; }
  local bin pid
  OWNER=$(stat -c %U "$dir")
  if [ -f "$dir/data/postmaster.pid" ]; then
    pid=$(head -n 1 "$dir/data/postmaster.pid")
    if bin=$(bindir); then
      as_owner "$bin/pg_ctl" -D "$dir/data" -m fast -w -t 20 stop >/dev/null 2>&1 \
        || as_owner "$bin/pg_ctl" -D "$dir/data" -m immediate -w -t 10 stop >/dev/null 2>&1 || true
    fi
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" 2>/dev/null || true; fi
  fi
  rm -rf "$dir"
}

case "${1:-}" in
  start|up) start ;;
  stop|down) stop "${2:-${TAPAS_PG_DIR:-}}" ;;
  *) echo "usage: deploy/pg.sh start | stop DIR" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# The team deployment of issue 24, natively on one machine (tests, CI, a try-out):
#
#   deploy/local.sh up              PostgreSQL (deploy/pg.sh), a Chroma server (`chroma run`), N replicas
#                                   `tapas-mcp serve --http --stateless` (TAPAS_DEPLOY_REPLICAS, default 2)
#                                   on free loopback ports sharing one TAPAS_DB_URL, TAPAS_HTTP_STATE_KEY,
#                                   TAPAS_CHROMA_URL and a generated TAPAS_HTTP_TOKEN (each with its own
#                                   TAPAS_HOME for local scratch), and HAProxy in front (round-robin, health
#                                   checks, redispatch on a refused connection). It waits until every part
#                                   answers, then prints one line per endpoint and setting:
#                                     balancer http://127.0.0.1:P/mcp
#                                     replica http://127.0.0.1:P1/mcp        (one line per replica, in order)
#                                     token T                                (the bearer token of every replica)
#                                     db-url postgresql://tapas:PW@127.0.0.1:P/tapas
#                                     chroma-url http://127.0.0.1:P
#                                     run-dir DIR                            (logs, pids, the haproxy config)
#   deploy/local.sh kill-replica N  SIGKILL to replica N's processes (the server and its workers, as when its
#                                   container dies); the balancer takes it out of the rotation
#   deploy/local.sh down            stops everything `up` started and removes the run dir (idempotent)
#
# The run dir: $TAPAS_DEPLOY_DIR when set (it must not exist yet), else a new /tmp/tapas-deploy.XXXXXX;
# kill-replica and down take it as their last argument or from $TAPAS_DEPLOY_DIR.
# Other settings: TAPAS_PYTHON (the interpreter with tapas-mcp and chromadb installed; default: the
# checkout's .venv, else python3), TAPAS_DEPLOY_ENV_<N> (a file of KEY=VALUE lines added to replica N's
# environment only, e.g. a scripted LLM for tests), TAPAS_DEPLOY_WAIT_S (how long each part may take
# to answer, default 120). The replicas inherit the caller's environment (TAPAS_* included, e.g.
# TAPAS_LLM_PROVIDER); the deployment's own settings override it.
# If a part cannot start, it says which and why (its log's tail) on stderr, stops what it had started
# and exits non-zero.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(dirname "$HERE")
say() { echo "local.sh: $*" >&2; }
die() { say "$*"; exit 1; }

python_bin() {
  if [ -n "${TAPAS_PYTHON:-}" ]; then echo "$TAPAS_PYTHON"
  elif [ -x "$REPO/.venv/bin/python" ]; then echo "$REPO/.venv/bin/python"
  else command -v python3 || die "python: none found (set TAPAS_PYTHON)"; fi
}

free_port() {
  "$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

# wait_http NAME PIDFILE LOG URL [CURL-ARGS...]: until URL answers 2xx (bounded), or the process died
wait_http() {
  local name=$1 pidfile=$2 logf=$3 url=$4 code
  shift 4
  local deadline=$((SECONDS + ${TAPAS_DEPLOY_WAIT_S:-120}))
  while :; do
    code=$(curl -s -o /dev/null -m 5 -w '%{http_code}' "$@" "$url" 2>/dev/null) || code=000
    case "$code" in 2??) return 0 ;; esac
    if [ -n "$pidfile" ] && ! kill -0 "$(cat "$pidfile")" 2>/dev/null; then
      tail -n 25 "$logf" >&2 || true
      die "$name: exited before it answered on $url (its log's tail above: $logf)"
    fi
    if [ "$SECONDS" -ge "$deadline" ]; then
      tail -n 25 "$logf" >&2 || true
      die "$name: no answer on $url within ${TAPAS_DEPLOY_WAIT_S:-120} s (last HTTP status $code; log tail above: $logf)"
    fi
    sleep 0.3
  done
}

# spawn NAME LOG CMD...: run CMD in its own session (pgid = its pid) with output to LOG; pid -> RUN/NAME.pid
spawn() {
  local name=$1 logf=$2
  shift 2
  setsid "$@" </dev/null >"$logf" 2>&1 &
  echo $! >"$RUN/$name.pid"
}

kill_group() {  # kill_group PIDFILE SIGNAL: the process, its process group, and its children's groups
  local pidfile=$1 sig=$2 pid p  # (the sandbox zygotes setsid themselves, so the group misses them)
  [ -f "$pidfile" ] || return 0
  pid=$(cat "$pidfile")
  for p in "$pid" $(pgrep -P "$pid" 2>/dev/null || true); do
    kill "-$sig" -- "-$p" 2>/dev/null || kill "-$sig" "$p" 2>/dev/null || true
  done
}

group_alive() { [ -f "$1" ] && kill -0 -- "-$(cat "$1")" 2>/dev/null; }

rundir() {
  local dir=${1:-${TAPAS_DEPLOY_DIR:-}}
  [ -n "$dir" ] || die "no run dir: pass the one 'up' printed (run-dir DIR) or set TAPAS_DEPLOY_DIR"
  echo "$dir"
}

down() {
  RUN=$(rundir "${1:-}")
  [ -d "$RUN" ] || { say "down: $RUN is gone already"; return 0; }
  [ -f "$RUN/.tapas-deploy" ] || die "down: $RUN is not a run dir made by deploy/local.sh up"
  local f i
  for f in "$RUN"/*.pid; do [ -e "$f" ] && kill_group "$f" TERM; done
  for i in $(seq 1 50); do  # up to 10 s for a clean exit, then SIGKILL
    local alive=0
    for f in "$RUN"/*.pid; do [ -e "$f" ] && group_alive "$f" && alive=1; done
    [ "$alive" -eq 0 ] && break
    sleep 0.2
  done
  for f in "$RUN"/*.pid; do [ -e "$f" ] && kill_group "$f" KILL; done
  if [ -f "$RUN/pg_dir" ]; then bash "$HERE/pg.sh" stop "$(cat "$RUN/pg_dir")" || true; fi
  rm -rf "$RUN"
}

kill_replica() {
  local n=${1:-}
  case "$n" in '' | *[!0-9]*) die "usage: deploy/local.sh kill-replica N [RUN_DIR]" ;; esac
  RUN=$(rundir "${2:-}")
  [ ! -f "$RUN/replica-$n.killed" ] || { say "kill-replica: replica $n was killed already"; return 0; }
  [ -f "$RUN/replica-$n.pid" ] || die "kill-replica: no replica $n in $RUN"
  kill_group "$RUN/replica-$n.pid" KILL
  local i
  for i in $(seq 1 50); do
    if ! group_alive "$RUN/replica-$n.pid"; then  # dead: down must not signal a pid the system may reuse
      mv "$RUN/replica-$n.pid" "$RUN/replica-$n.killed"
      return 0
    fi
    sleep 0.1
  done
  die "kill-replica: replica $n (pid $(cat "$RUN/replica-$n.pid")) still runs after SIGKILL"
}

servers_cfg() {  # servers_cfg ADDR:PORT...: the second haproxy file (compose's is deploy/haproxy-servers.cfg)
  local addr
  echo "backend tapas"
  for addr in "$@"; do echo "    server $addr $addr check"; done
}

up() {
  command -v curl >/dev/null || die "curl: not installed (apt-get install curl)"
  command -v setsid >/dev/null || die "setsid: not installed (util-linux)"
  PY=$(python_bin)
  "$PY" -c 'import tapas_mcp' 2>/dev/null || die "python: $PY cannot import tapas_mcp (set TAPAS_PYTHON)"
  local n=${TAPAS_DEPLOY_REPLICAS:-2}
  case "$n" in '' | *[!0-9]* | 0) die "TAPAS_DEPLOY_REPLICAS must be a positive number, got '$n'" ;; esac
  if ! command -v haproxy >/dev/null; then
    [ "$(id -u)" -eq 0 ] || die "haproxy: not installed and not root to install it (apt-get install haproxy)"
    say "haproxy: not installed; apt-get install -y -qq haproxy"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq haproxy >/dev/null; } \
      || die "haproxy: apt-get install haproxy failed (see above)"
  fi
  local chroma
  chroma="$(dirname "$PY")/chroma"
  [ -x "$chroma" ] || chroma=$(command -v chroma) || die "chroma: no 'chroma' next to $PY nor on PATH (pip install chromadb)"
  if [ -n "${TAPAS_DEPLOY_DIR:-}" ]; then
    RUN=$TAPAS_DEPLOY_DIR
    [ ! -e "$RUN" ] || die "run dir: $RUN exists already (down it first, or unset TAPAS_DEPLOY_DIR)"
    mkdir -p "$RUN"
  else
    RUN=$(mktemp -d "${TMPDIR:-/tmp}/tapas-deploy.XXXXXX") || die "run dir: cannot create one under ${TMPDIR:-/tmp}"
  fi
  chmod 700 "$RUN"
  touch "$RUN/.tapas-deploy"
  trap 'say "up failed; stopping what it started"; down "$RUN" >/dev/null 2>&1 || true' EXIT

  local pg_out db_url
  pg_out=$(bash "$HERE/pg.sh" start) || die "postgresql: did not start (deploy/pg.sh said why above)"
  printf '%s\n' "$pg_out" | sed -n 's/^TAPAS_PG_DIR=//p' >"$RUN/pg_dir"
  db_url=$(printf '%s\n' "$pg_out" | sed -n 's/^TAPAS_TEST_PG_URL=//p')

  local cport
  cport=$(free_port)
  spawn chroma "$RUN/chroma.log" "$chroma" run --path "$RUN/chroma" --host 127.0.0.1 --port "$cport"
  wait_http chroma "$RUN/chroma.pid" "$RUN/chroma.log" "http://127.0.0.1:$cport/api/v2/heartbeat"

  local token key i port addrs=()
  token=$("$PY" -c 'import secrets; print(secrets.token_urlsafe(32))')
  key=$("$PY" -c 'import secrets; print(secrets.token_hex(32))')
  printf '%s\n' "$token" >"$RUN/token"
  for i in $(seq 1 "$n"); do
    port=$(free_port)
    addrs+=("127.0.0.1:$port")
    mkdir -p "$RUN/replica-$i/home"
    local extra=()
    local envfile_var="TAPAS_DEPLOY_ENV_$i"
    if [ -n "${!envfile_var:-}" ]; then
      [ -f "${!envfile_var}" ] || die "replica $i: $envfile_var=${!envfile_var} is not a file"
      mapfile -t extra < <(grep -v '^\s*\(#\|$\)' "${!envfile_var}")
    fi
    spawn "replica-$i" "$RUN/replica-$i.log" env "${extra[@]}" \
      TAPAS_HOME="$RUN/replica-$i/home" TAPAS_DB_URL="$db_url" TAPAS_HTTP_STATE_KEY="$key" \
      TAPAS_HTTP_TOKEN="$token" TAPAS_CHROMA_URL="http://127.0.0.1:$cport" \
      "$PY" -m tapas_mcp serve --http --stateless --host 127.0.0.1 --port "$port"
  done
  # all replicas start together (they race for the migrations); then wait for each
  for i in $(seq 1 "$n"); do
    wait_http "replica $i" "$RUN/replica-$i.pid" "$RUN/replica-$i.log" "http://${addrs[$((i - 1))]}/mcp" \
      -H "Authorization: Bearer $token" -H 'Accept: application/json, text/event-stream' \
      -H 'Content-Type: application/json' -X POST -d '{"jsonrpc":"2.0","id":1,"method":"ping"}'
  done

  local bport sport
  bport=$(free_port)
  sport=$(free_port)
  servers_cfg "${addrs[@]}" >"$RUN/haproxy-servers.cfg"
  export TAPAS_LB_BIND="127.0.0.1:$bport" TAPAS_LB_STATS_BIND="127.0.0.1:$sport" TAPAS_HTTP_TOKEN="$token"
  local hacfg=(-f "$HERE/haproxy.cfg" -f "$RUN/haproxy-servers.cfg")
  haproxy -c -q "${hacfg[@]}" >"$RUN/haproxy.log" 2>&1 \
    || { cat "$RUN/haproxy.log" >&2; die "haproxy: its config (deploy/haproxy.cfg + $RUN/haproxy-servers.cfg) is invalid (above)"; }
  spawn haproxy "$RUN/haproxy.log" haproxy -db "${hacfg[@]}"
  wait_http "haproxy" "$RUN/haproxy.pid" "$RUN/haproxy.log" "http://127.0.0.1:$bport/mcp" \
    -H "Authorization: Bearer $token" -H 'Accept: application/json, text/event-stream' \
    -H 'Content-Type: application/json' -X POST -d '{"jsonrpc":"2.0","id":1,"method":"ping"}'
  # and until the balancer's health checks see every replica up (the first checks run after `inter`)
  local deadline=$((SECONDS + ${TAPAS_DEPLOY_WAIT_S:-120}))
  until [ "$(curl -s -m 5 "http://127.0.0.1:$sport/haproxy-status;csv" | grep -c '^tapas,127\.0\.0\.1:[0-9]*,.*,UP,')" -eq "$n" ]; do
    [ "$SECONDS" -lt "$deadline" ] || { tail -n 25 "$RUN/haproxy.log" >&2; die "haproxy: its health checks did not see all $n replicas up"; }
    sleep 0.3
  done

  trap - EXIT
  echo "balancer http://127.0.0.1:$bport/mcp"
  for i in $(seq 1 "$n"); do echo "replica http://${addrs[$((i - 1))]}/mcp"; done
  echo "token $token"
  echo "db-url $db_url"
  echo "chroma-url http://127.0.0.1:$cport"
  echo "status http://127.0.0.1:$sport/haproxy-status"
  echo "run-dir $RUN"
}

case "${1:-}" in
  up) up ;;
  kill-replica) kill_replica "${2:-}" "${3:-}" ;;
  down) down "${2:-}" ;;
  *) echo "usage: deploy/local.sh up | kill-replica N [RUN_DIR] | down [RUN_DIR]" >&2; exit 2 ;;
esac

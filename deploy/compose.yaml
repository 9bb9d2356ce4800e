# The team deployment of issue 24 for a container engine (docker compose / podman compose), the same
# set deploy/local.sh starts natively: PostgreSQL, a Chroma server, two stateless replicas built from
# this checkout's wheel (deploy/Dockerfile), HAProxy in front with deploy/haproxy.cfg (the file
# local.sh uses) and deploy/haproxy-servers.cfg (the replicas below).
# NOT RUN in this project's CI (it has no container engine): tests/deploy/test_compose.py only checks
# that it agrees with local.sh (services, env var names, ports). docs/DEPLOY.md has the details.
#
#   export TAPAS_HTTP_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')
#   export TAPAS_HTTP_STATE_KEY=$(python3 -c 'import secrets; print(secrets.token_hex(32))')
#   export TAPAS_PG_PASSWORD=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
#   docker compose -f deploy/compose.yaml up -d --build
#   # clients: http://127.0.0.1:8765/mcp with "Authorization: Bearer $TAPAS_HTTP_TOKEN"
#
# A third replica: copy replica2 as replica3 (TAPAS_HTTP_ALLOWED_HOSTS: replica3) and add its
# `server replica3:8765 replica3:8765 check` line to haproxy-servers.cfg.
name: tapas

x-replica-env: &replica-env
  TAPAS_DB_URL: postgresql://tapas:${TAPAS_PG_PASSWORD:?set TAPAS_PG_PASSWORD}@postgres:5432/tapas
  TAPAS_HTTP_STATE_KEY: ${TAPAS_HTTP_STATE_KEY:?set TAPAS_HTTP_STATE_KEY (the same for every replica)}
  TAPAS_HTTP_TOKEN: ${TAPAS_HTTP_TOKEN:?set TAPAS_HTTP_TOKEN (the bearer token of every request)}
  TAPAS_CHROMA_URL: http://chroma:8000
  TAPAS_HOME: /var/lib/tapas
  # docker's default profile lacks what the strict sandbox needs (network namespaces, Landlock on
  # older kernels): best_effort lists the missing layers at start (README, sandbox_unavailable)
  TAPAS_SANDBOX_MODE: ${TAPAS_SANDBOX_MODE:-best_effort}

x-replica: &replica
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: tapas-mcp:local
  command: [serve, --http, --stateless, --host, 0.0.0.0, --port, "8765"]
  restart: unless-stopped
  depends_on:
    postgres: {condition: service_healthy}
    chroma: {condition: service_started}
  healthcheck:
    test: [CMD, python, -c, "import socket; socket.create_connection(('127.0.0.1', 8765), 2)"]
    interval: 5s
    timeout: 3s
    retries: 20

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: tapas
      POSTGRES_PASSWORD: ${TAPAS_PG_PASSWORD:?set TAPAS_PG_PASSWORD}
      POSTGRES_DB: tapas
    volumes: [pg-data:/var/lib/postgresql/data]
    healthcheck:
      test: [CMD, pg_isready, -U, tapas, -d, tapas]
      interval: 2s
      timeout: 3s
      retries: 30

  chroma:
    # keep the server's version that of chromadb in requirements.lock
    image: chromadb/chroma:1.5.9
    volumes: [chroma-data:/data]

  replica1:
    <<: *replica
    environment:
      <<: *replica-env
      TAPAS_HTTP_ALLOWED_HOSTS: replica1   # the Host HAProxy sends (the server's name in haproxy-servers.cfg)
    volumes: [replica1-home:/var/lib/tapas]

  replica2:
    <<: *replica
    environment:
      <<: *replica-env
      TAPAS_HTTP_ALLOWED_HOSTS: replica2
    volumes: [replica2-home:/var/lib/tapas]

  haproxy:
    image: haproxy:2.6
    command: [haproxy, -f, /usr/local/etc/haproxy/haproxy.cfg, -f, /usr/local/etc/haproxy/servers.cfg]
    environment:
      TAPAS_LB_BIND: ":8765"
      TAPAS_LB_STATS_BIND: "127.0.0.1:8404"
      TAPAS_HTTP_TOKEN: ${TAPAS_HTTP_TOKEN:?set TAPAS_HTTP_TOKEN}
    volumes:
      - ./haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
      - ./haproxy-servers.cfg:/usr/local/etc/haproxy/servers.cfg:ro
    ports: ["127.0.0.1:8765:8765"]
    depends_on:
      replica1: {condition: service_healthy}
      replica2: {condition: service_healthy}

volumes:
  pg-data:
  chroma-data:
  replica1-home:
  replica2-home:

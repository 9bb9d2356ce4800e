# A TAPAS-MCP replica image for deploy/compose.yaml: the locked dependencies, then this checkout's
# wheel (as a user installs it). Build from the repository root:
#   docker build -f deploy/Dockerfile -t tapas-mcp:local .
# Not built in this project's CI (no container engine there).
FROM python:3.11-slim-bookworm AS wheel
WORKDIR /src
COPY . .
RUN pip wheel --no-cache-dir --no-deps -w /wheels .

FROM python:3.11-slim-bookworm
# ENHSP (numeric planning) runs on Java 17
RUN apt-get update && apt-get install -y --no-install-recommends openjdk-17-jre-headless \
    && rm -rf /var/lib/apt/lists/*
COPY requirements.lock /tmp/requirements.lock
RUN pip install --no-cache-dir -r /tmp/requirements.lock
COPY --from=wheel /wheels /wheels
RUN pip install --no-cache-dir --no-deps /wheels/*.whl && rm -rf /wheels
ENV TAPAS_HOME=/var/lib/tapas
RUN mkdir -p /var/lib/tapas
EXPOSE 8765
ENTRYPOINT ["tapas-mcp"]
CMD ["serve", "--http", "--stateless", "--host", "0.0.0.0", "--port", "8765"]

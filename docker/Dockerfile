# The locomotion REST service. Build from the repository root:
#   docker build -f docker/Dockerfile -t locomotion .
#   docker run -p 8000:8000 -v locomotion-data:/data locomotion
#   docker run -p 8000:8000 -v "$PWD/data:/data" --cpus 2 locomotion   # a bind mount: owned by uid 10001
# Same start-up as `make run` (locomotion serve), listening on all interfaces inside the container.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    LOCOMOTION_DATA_DIR=/data

WORKDIR /app
# The dependencies first, exactly as pinned (and hashed) in requirements.lock (`make lock` rewrites it from
# pyproject.toml): the library with the extras [service] and [distributed], so the image runs `locomotion serve`
# in either mode and `locomotion worker`; the same image from the same commit, and a cached layer while only
# the code changes.
COPY requirements.lock ./
RUN pip install --require-hashes --no-deps -r requirements.lock
COPY pyproject.toml README.md LICENSE ./
COPY locomotion ./locomotion
COPY locomotion_service ./locomotion_service
# The service runs as uid 10001 (user and group `locomotion`): a bind-mounted data directory must be
# writable by that uid (`sudo chown -R 10001:10001 ./data`, or `docker run --user "$(id -u):$(id -g)"`).
RUN pip install --no-deps --no-build-isolation . \
    && groupadd --gid 10001 locomotion \
    && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin locomotion \
    && mkdir -p /data \
    && chown locomotion:locomotion /data

USER locomotion
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]

CMD ["locomotion", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]

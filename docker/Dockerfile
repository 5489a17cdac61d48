# The locomotion REST service. Build from the repository root:
#   docker build -f docker/Dockerfile -t locomotion .
#   docker run -p 8000:8000 -v locomotion-data:/data locomotion
# Same start-up as `make run` (locomotion serve), listening on all interfaces inside the container.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    LOCOMOTION_DATA_DIR=/data

WORKDIR /app
COPY pyproject.toml README.md ./
COPY locomotion ./locomotion
COPY service ./service
RUN pip install . \
    && useradd --create-home --uid 10001 --shell /usr/sbin/nologin locomotion \
    && mkdir -p /data \
    && chown locomotion:locomotion /data

USER locomotion
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]

CMD ["locomotion", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]

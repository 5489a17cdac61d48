# `docker compose -f docker/compose.yaml up --build`: the service on http://127.0.0.1:8000
# with its SQLite database and BVH files in the named volume `locomotion-data`.
services:
  locomotion:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: locomotion:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      LOCOMOTION_DATA_DIR: /data
      # Limits (defaults shown): uncomment to change.
      # LOCOMOTION_MAX_UPLOAD_BYTES: "33554432"
      # LOCOMOTION_MAX_CLIPS_PER_SESSION: "1000"
      # LOCOMOTION_MAX_JOBS_IN_FLIGHT: "8"
      # LOCOMOTION_SESSION_TTL_SECONDS: "604800"
      # LOCOMOTION_WORKERS: "2"
    # A bind mount instead (./data:/data) must be writable by the image's uid 10001 (see the README).
    volumes:
      - locomotion-data:/data
    restart: unless-stopped
    stop_grace_period: 10s

volumes:
  locomotion-data:

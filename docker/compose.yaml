# A distributed run in containers (Compose v2 `docker compose` and v1.29 `docker-compose` both read it).
# From the repository root (docs/deploy.md, "Containers"):
#   docker compose -f docker/compose.yaml up --build --scale uav=9
# Each `up` flies a fresh run id with fresh passwords (the setup service) and ends by itself once
# the recorder has written runs/compose/<run id>/ (runs/compose/latest). The router is reachable
# only on the internal network `swarm`: nothing is published on the host. How the replicas of
# `uav` pick their UAVs, and which container can read which credentials: docker/service.py.
# Settings: SCENARIO (a path inside the image, default scenarios/paper-4.toml), MODE, RATE,
# ZENSWARM_IMAGE (tag), ZENSWARM_RESULTS (host folder, relative to docker/), BASE (build base),
# PIP_ARGS (e.g. --no-index with the wheels in docker/wheels/: a build that downloads nothing).
x-service: &service
  # every service names the same build, so any Compose builds (or finds) the one image before it starts
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args: { BASE: "${BASE:-python:3.11-slim}", PIP_ARGS: "${PIP_ARGS:-}" }
  image: ${ZENSWARM_IMAGE:-zenswarm:latest}
  init: true
  networks: [swarm]
  environment:
    SCENARIO: ${SCENARIO:-scenarios/paper-4.toml}
    MODE: ${MODE:-lockstep}
    RATE: ${RATE:-1}
  depends_on:
    router: { condition: service_healthy }

services:
  setup:
    <<: *service
    command: ["python", "docker/service.py", "setup"]
    depends_on: {}
    volumes:
      - run-info:/run-info
      - router-secrets:/volumes/router
      - clock-secrets:/volumes/clock
      - recorder-secrets:/volumes/recorder
      - uav-secrets:/volumes/uav

  router:
    <<: *service
    command: ["python", "docker/service.py", "router"]
    depends_on:
      setup: { condition: service_completed_successfully }
    volumes: ["run-info:/run-info:ro", "router-secrets:/secrets:ro"]
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1)"]
      interval: 1s
      timeout: 2s
      retries: 60

  recorder:
    <<: *service
    command: ["python", "docker/service.py", "recorder"]
    volumes:
      - run-info:/run-info
      - recorder-secrets:/secrets:ro
      - ${ZENSWARM_RESULTS:-../runs/compose}:/results

  clock:
    <<: *service
    command: ["python", "docker/service.py", "clock"]
    volumes: ["run-info:/run-info:ro", "clock-secrets:/secrets:ro"]

  uav:
    <<: *service
    command: ["python", "docker/service.py", "uav"]
    volumes: ["run-info:/run-info:ro", "uav-secrets:/secrets:ro"]

networks:
  swarm:
    internal: true  # no route off the host, no NAT: the swarm talks only to itself

volumes:
  run-info:
  router-secrets:
  clock-secrets:
  recorder-secrets:
  uav-secrets:

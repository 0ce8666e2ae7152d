# Distributed paper-4 run: router, recorder, clock and nine UAV processes, one container each.
# UNTESTED (no docker daemon on the build VM). Usage:
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit
# Outputs land in ./runs/paper-4-docker (metrics.json, trajectory.npz, states.log, figures).
# UDP multicast does not cross Docker networks: every client connects to tcp/router:7447.
x-service: &service
  build: { context: .., dockerfile: docker/Dockerfile }
  image: zenswarm:latest
  init: true
  depends_on: [router]
  restart: on-failure  # a client started before the router is up fails fast; retry

services:
  router:
    build: { context: .., dockerfile: docker/Dockerfile }
    image: zenswarm:latest
    init: true
    command: ["python", "-m", "zenswarm.router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]

  recorder:
    <<: *service
    command: ["python", "-m", "zenswarm.analysis", "record", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--out", "/runs/paper-4-docker"]
    volumes: ["../runs:/runs"]

  clock:
    <<: *service
    depends_on: [router, recorder]
    command: ["python", "-m", "zenswarm.sim_clock", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--mode", "lockstep", "--wait-for", "recorder/recorder"]

  uav1:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav1"]

  uav2:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav2"]

  uav3:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav3"]

  uav4:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav4"]

  uav5:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav5"]

  uav6:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav6"]

  uav7:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav7"]

  uav8:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav8"]

  uav9:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav9"]

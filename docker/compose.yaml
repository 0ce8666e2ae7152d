# Distributed paper-4 run: router, recorder, clock and nine UAV processes, one container each.
# UNTESTED (no docker daemon on the build VM). Usage, from the repository root:
#   zenswarm credentials scenarios/paper-4.toml --run-id paper-4-docker --out runs/paper-4-docker-secrets --router-sees /secrets
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit
#   rm -r runs/paper-4-docker-secrets   # fresh passwords for the next deployment
# Each container mounts only its own credentials file (the router: its config and dictionary);
# the router's ACL lets each UAV put only on its own keys of run paper-4-docker.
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
    command: ["python", "-m", "zenswarm.router", "--listen", "tcp/0.0.0.0:7447", "--auth", "/secrets/router.json5"]
    ports: ["127.0.0.1:7447:7447"]  # loopback of the host only: usrpwd over plain TCP is in clear
    volumes:
      - ../runs/paper-4-docker-secrets/router.json5:/secrets/router.json5:ro
      - ../runs/paper-4-docker-secrets/users.txt:/secrets/users.txt:ro

  recorder:
    <<: *service
    command: ["python", "-m", "zenswarm.analysis", "record", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--out", "/runs/paper-4-docker", "--credentials", "/secrets/recorder.json"]
    volumes: ["../runs/paper-4-docker:/runs/paper-4-docker", "../runs/paper-4-docker-secrets/recorder.json:/secrets/recorder.json:ro"]

  clock:
    <<: *service
    depends_on: [router, recorder]
    command: ["python", "-m", "zenswarm.sim_clock", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--mode", "lockstep", "--wait-for", "recorder/recorder", "--credentials", "/secrets/clock.json"]
    volumes: ["../runs/paper-4-docker-secrets/clock.json:/secrets/clock.json:ro"]

  uav1:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav1", "--credentials", "/secrets/uav1.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav1.json:/secrets/uav1.json:ro"]

  uav2:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav2", "--credentials", "/secrets/uav2.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav2.json:/secrets/uav2.json:ro"]

  uav3:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav3", "--credentials", "/secrets/uav3.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav3.json:/secrets/uav3.json:ro"]

  uav4:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav4", "--credentials", "/secrets/uav4.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav4.json:/secrets/uav4.json:ro"]

  uav5:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav5", "--credentials", "/secrets/uav5.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav5.json:/secrets/uav5.json:ro"]

  uav6:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav6", "--credentials", "/secrets/uav6.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav6.json:/secrets/uav6.json:ro"]

  uav7:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav7", "--credentials", "/secrets/uav7.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav7.json:/secrets/uav7.json:ro"]

  uav8:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav8", "--credentials", "/secrets/uav8.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav8.json:/secrets/uav8.json:ro"]

  uav9:
    <<: *service
    command: ["python", "-m", "zenswarm.agents", "--scenario", "scenarios/paper-4.toml", "--run-id", "paper-4-docker", "--connect", "tcp/router:7447", "--uav-id", "uav9", "--credentials", "/secrets/uav9.json"]
    volumes: ["../runs/paper-4-docker-secrets/uav9.json:/secrets/uav9.json:ro"]

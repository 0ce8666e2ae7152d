# One image for every service of docker/compose.yaml (setup, router, recorder, clock, uav) and for the
# CLI (`docker run --rm IMAGE zenswarm simulate scenarios/paper-4.toml --out /tmp/run`).
# BASE: any image with Python >= 3.11 and its venv module (default: the official slim image).
# PIP_ARGS: extra pip options; an offline build (`--network=none`) passes "--no-index" and puts every
# wheel it needs (requirements.lock's and setuptools) in docker/wheels/, as scripts/compose-test does.
ARG BASE=python:3.11-slim

FROM ${BASE} AS build
ARG PIP_ARGS=""
COPY docker/wheels/ /tmp/wheels/
COPY pyproject.toml README.md requirements.lock /tmp/src/
COPY zenswarm /tmp/src/zenswarm
COPY agents /tmp/src/agents
COPY sim_clock /tmp/src/sim_clock
COPY analysis /tmp/src/analysis
COPY broker_config /tmp/src/broker_config
COPY scenarios /tmp/src/scenarios
# the locked versions (requirements.lock), then zenswarm itself without letting pip pick others
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --disable-pip-version-check \
        --find-links /tmp/wheels ${PIP_ARGS} -r /tmp/src/requirements.lock \
    && /opt/venv/bin/pip install --no-cache-dir --disable-pip-version-check \
        --find-links /tmp/wheels ${PIP_ARGS} --no-deps /tmp/src

# the wheels and the sources stay in the build stage: only the installed venv is shipped
FROM ${BASE}
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 PATH=/opt/venv/bin:$PATH
COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY scenarios /app/scenarios
COPY docker/service.py /app/docker/service.py
RUN python -c "import zenswarm.bus, zenswarm.analysis.plots" && zenswarm --help > /dev/null
# numba's machine code for the UAV step, compiled once here into the venv (≈ 16 CPU s): UAV containers
# that start at the same time then load it (≈ 0.5 s each) instead of each compiling it before joining
RUN python -c "from zenswarm.compiled import warm; from zenswarm.scenario import load_scenario; \
warm(load_scenario('scenarios/paper-4.toml').params)"
# 7447/tcp: the zenoh protocol (router only; compose.yaml publishes nothing on the host)
EXPOSE 7447
CMD ["zenswarm", "--help"]

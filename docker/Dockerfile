# zenswarm services image (UNTESTED here: no docker daemon on the build VM).
# One image, many roles: the compose file picks the entry point per service.
FROM python:3.11-slim
WORKDIR /app
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1
COPY pyproject.toml README.md ./
COPY zenswarm ./zenswarm
COPY agents ./agents
COPY sim_clock ./sim_clock
COPY analysis ./analysis
COPY broker_config ./broker_config
COPY scenarios ./scenarios
RUN pip install --no-cache-dir .
# 7447/tcp: the zenoh protocol (router only)
EXPOSE 7447
# the router's config and users come from a mounted secrets folder (`zenswarm credentials`)
CMD ["python", "-m", "zenswarm.router", "--listen", "tcp/0.0.0.0:7447", "--auth", "/secrets/router.json5"]

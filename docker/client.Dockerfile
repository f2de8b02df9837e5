# syntax=docker/dockerfile:1
# A NAVREN vehicle client: `navren sim` (pybullet) and `navren drone` (AR.Drone 2.0, PyAV),
# plus the small `navren autotrain` and `navren probe` verbs. No torch: clients are thin
# (DESIGN §1), so the package goes in without its server dependencies.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS build
# pybullet has wheels for x86_64 only; elsewhere (arm64) it compiles, hence a compiler here.
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends g++ \
 && rm -rf /var/lib/apt/lists/*
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PATH=/opt/venv/bin:$PATH
WORKDIR /src
COPY docker/client-requirements.txt ./
RUN python -m venv /opt/venv \
 && pip install --no-cache-dir -r client-requirements.txt
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY server server
COPY sim_client sim_client
COPY drone_client drone_client
RUN pip install --no-cache-dir --no-deps .

FROM ${PYTHON_IMAGE}
RUN useradd --create-home --uid 10001 --user-group navren
COPY --from=build /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1
USER 10001:10001
WORKDIR /home/navren
ENTRYPOINT ["navren"]
CMD ["sim", "--arena", "hallway", "--vehicle", "sim-{hostname}"]

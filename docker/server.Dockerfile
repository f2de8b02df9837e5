# syntax=docker/dockerfile:1
# The NAVREN server: the control panel with its training sessions, learner, replay store
# and checkpoints (`navren panel`). torch from PyPI is the CUDA build, which also runs on
# a host without a GPU; --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
# builds a smaller CPU-only image. Nothing is downloaded at run time: the depth checkpoint
# ships in server/depth/weights.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS build
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX_URL=https://pypi.org/simple
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PATH=/opt/venv/bin:$PATH
RUN python -m venv /opt/venv \
 && pip install --no-cache-dir --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}"
WORKDIR /src
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY server server
COPY sim_client sim_client
COPY drone_client drone_client
RUN pip install --no-cache-dir .

FROM ${PYTHON_IMAGE}
# A named volume mounted on /data starts with this folder's owner: the navren user.
RUN useradd --create-home --uid 10001 --user-group navren \
 && mkdir /data && chown navren:navren /data
COPY --from=build /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1
USER 10001:10001
WORKDIR /home/navren
EXPOSE 8000
ENTRYPOINT ["navren"]
CMD ["panel", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]

# CPU image: API, queue and workers of orthodem. Build from the repository root:
#   docker build -f docker/Dockerfile -t orthodem .
# CUDA image: docker build -f docker/Dockerfile --build-arg BASE=nvidia/cuda:12.6.3-runtime-ubuntu24.04 -t orthodem:cuda .
ARG BASE=python:3.12-slim
FROM ${BASE}
RUN if ! command -v python3 >/dev/null; then apt-get update && apt-get install -y --no-install-recommends python3 python3-venv && rm -rf /var/lib/apt/lists/*; fi
RUN python3 -m venv /opt/orthodem
ENV PATH=/opt/orthodem/bin:$PATH PYTHONUNBUFFERED=1 ORTHODEM_DATA_DIR=/data ORTHODEM_HOST=0.0.0.0
WORKDIR /src
COPY pyproject.toml README.md ./
COPY kernels kernels
COPY schemas schemas
COPY service service
COPY examples /opt/orthodem/examples
RUN pip install --no-cache-dir .
RUN useradd --create-home --uid 1000 orthodem && mkdir -p /data && chown orthodem /data
USER orthodem
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
# binding beyond localhost needs ORTHODEM_API_TOKENS (comma-separated bearer tokens of 32 characters or more);
# `docker run` alone serves with one worker; compose runs the API and the workers apart
CMD ["orthodem", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "1"]

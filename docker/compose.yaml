# docker compose -f docker/compose.yaml up --build
# api: the HTTP API and dashboard; worker: runs the jobs. Both share the data volume
# (SQLite queue, results). Scale workers with: --scale worker=4
services:
  api:
    build: {context: .., dockerfile: docker/Dockerfile}
    environment:
      ORTHODEM_API_TOKENS: ${ORTHODEM_API_TOKENS:?set ORTHODEM_API_TOKENS}
    command: ["orthodem", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
    ports: ["8000:8000"]
    volumes: [data:/data]
  worker:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["orthodem", "worker"]
    volumes: [data:/data]
    restart: unless-stopped
volumes:
  data: {}

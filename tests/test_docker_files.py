"""Static checks of docker/ (no Docker engine runs on these machines, so the image
is not built here): every path the Dockerfile copies exists, the image runs the
contract's commands, and compose shares one data volume between api and worker."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_dockerfile_copies_existing_paths_and_runs_serve():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    copies = re.findall(r"^COPY\s+(.+?)\s+\S+$", text, flags=re.M)
    sources = [s for line in copies for s in line.split()]
    assert sources and all((ROOT / s).exists() for s in sources), sources
    assert re.search(r"^USER\s+orthodem$", text, flags=re.M)          # non-root
    assert "VOLUME /data" in text and "ORTHODEM_DATA_DIR=/data" in text
    assert '"orthodem", "serve"' in text
    cmd = re.search(r"^CMD (\[.*\])$", text, flags=re.M).group(1)
    assert '"--workers", "1"' in cmd                                     # docker run alone runs the jobs
    assert re.search(r"^HEALTHCHECK .*\n?.*/healthz", text, flags=re.M)
    assert "COPY examples" in text
    assert "ARG BASE=" in text                                           # CUDA base by build arg


def test_compose_shares_the_data_volume():
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    assert api["volumes"] == worker["volumes"] == ["data:/data"]
    assert worker["command"] == ["orthodem", "worker"]
    assert api["command"][-2:] == ["--workers", "0"]                    # the API apart from its workers
    assert "ORTHODEM_API_TOKENS" in api["environment"]
    assert "data" in compose["volumes"]

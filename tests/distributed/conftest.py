"""Shared fixtures: a real S3 endpoint on loopback (moto's standalone server) and a real
dask.distributed LocalCluster with two worker processes. Skipped without the extras."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from benchmarks.common import free_port

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_LOGS = ROOT / "sample_logs"
BUCKET = "fleet-logs"


@pytest.fixture(scope="session")
def s3_endpoint() -> Iterator[str | None]:
    """Start moto's S3 server on 127.0.0.1 and point fsspec/botocore at it (in this process and
    in every process started after it: pool workers and cluster workers). None without moto."""
    try:
        from moto.server import ThreadedMotoServer
    except ImportError:
        yield None
        return
    port = free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    url = f"http://127.0.0.1:{port}"
    env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
           "AWS_DEFAULT_REGION": "us-east-1", "FSSPEC_S3_ENDPOINT_URL": url, "AWS_ENDPOINT_URL": url}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        import fsspec.config

        saved_conf = fsspec.config.conf.get("s3")
        fsspec.config.conf["s3"] = {"endpoint_url": url}
    except ImportError:
        saved_conf = None
    try:
        yield url
    finally:
        server.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        try:
            import fsspec.config

            if saved_conf is None:
                fsspec.config.conf.pop("s3", None)
            else:
                fsspec.config.conf["s3"] = saved_conf
        except ImportError:
            pass


@pytest.fixture(scope="session")
def cluster(s3_endpoint: str | None) -> Iterator[object]:
    """LocalCluster, 2 worker processes x 1 thread (started after the S3 environment is set)."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                      host="127.0.0.1", silence_logs=logging.ERROR) as lc:
        yield lc

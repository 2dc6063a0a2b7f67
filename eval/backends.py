"""Where the pairs run: joblib's processes on this machine, or joblib's dask backend on a cluster."""

from __future__ import annotations

from contextlib import contextmanager

BACKENDS = ("local", "dask", "dask-local")


@contextmanager
def parallel_backend(backend: str = "local", scheduler: str | None = None, workers: int = 2):
    """joblib's processes here, or joblib's dask backend on a cluster (an address) or a LocalCluster."""
    if backend == "local":
        yield
        return
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise RuntimeError("the dask backends need dask.distributed: pip install 'snk-bench[dask]'") from None
    from joblib import parallel_config

    cluster = None
    if backend == "dask-local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
        client = Client(cluster)
    else:
        if not scheduler:
            raise ValueError("--backend dask needs --scheduler ADDRESS (for example tcp://10.0.0.5:8786)")
        client = Client(scheduler)
    try:
        with parallel_config(backend="dask"):
            yield
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

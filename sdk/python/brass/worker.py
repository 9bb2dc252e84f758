"""``python -m brass.worker``: the process a runtime starts for one replica."""

from ._instances import InstancePool, load_service_class
from ._worker import Worker, WorkerConfig, main

__all__ = ["InstancePool", "Worker", "WorkerConfig", "load_service_class", "main"]

if __name__ == "__main__":
    raise SystemExit(main())

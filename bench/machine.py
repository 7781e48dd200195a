"""What a benchmark ran on, printed beside its figures."""

import os
import platform

from sim.pipelines.provenance import cpu_model


def describe() -> str:
    return (f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{platform.system()}")

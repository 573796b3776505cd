"""What several benchmark scripts share: the peak memory of a process and a module of
granimg as it was at another git revision (the baseline measured in the same run)."""

from __future__ import annotations

import importlib.util
import resource
import subprocess
import tempfile
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def peak_rss_mib() -> float:
    """This process's peak resident set [MiB]: VmHWM (reset at exec, unlike ru_maxrss,
    which a child inherits from the parent that rendered the video)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def stream_sum(data) -> int:
    """Sum of every pixel of a dask-backed video's `data`, dask chunk by dask chunk: the
    loader's bare streaming rate, the baseline the stages are measured against."""
    import numpy as np

    total = 0
    for a, b in zip(np.cumsum((0,) + data.chunks[0])[:-1], np.cumsum(data.chunks[0])):
        total += int(data[a:b].sum().compute())
    return total


def module_at(rev: str, relpath: str) -> ModuleType:
    """The file `relpath` (e.g. ``"granimg/laser.py"``) of git revision `rev`, imported as
    a module of its own (it imports the rest of granimg from this tree).

    Raises
    ------
    OSError, subprocess.CalledProcessError
        No git, or `rev` or `relpath` unknown to it.
    """
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{relpath}"],
                         check=True, capture_output=True, text=True).stdout
    name = f"{Path(relpath).stem}_{rev}"
    path = Path(tempfile.mkdtemp()) / f"{name}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

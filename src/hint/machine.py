"""What machine a measurement ran on (for reports and benchmark tables)."""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_info(device: str = "cpu") -> dict:
    import torch

    info = {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "device": device,
    }
    if str(device).startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name()
    with contextlib.suppress(OSError):
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    return info


def machine_line(info: dict) -> str:
    """``machine_info`` as one readable line for reports."""
    parts = [
        f"{info['cpu']}, {info['cores']} cores",
        f"Python {info['python']}",
        f"torch {info['torch']}",
        f"device {info['device']}",
    ]
    if "gpu" in info:
        parts.append(info["gpu"])
    if "load_average" in info:
        parts.append("load average " + " / ".join(f"{x:.1f}" for x in info["load_average"]))
    return ", ".join(parts)


def quiet_known_warnings() -> None:
    """Silence warnings of the pinned stack that say nothing about the user's run
    (PEFT 0.22 warns on import that it will drop transformers 5.5, which lerobot 0.6.1
    pins)."""
    import warnings

    warnings.filterwarnings(
        "ignore", message=r"Support for Transformers < 5\.6", category=FutureWarning
    )

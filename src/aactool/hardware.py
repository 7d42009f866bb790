"""What this machine computes on: the device a run's ``device: auto`` means, and whether its
bf16 matmuls are fast enough for ``precision: auto`` to mean bf16."""
from __future__ import annotations

import torch


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        from .errors import ConfigError
        raise ConfigError(f"device {device!r}, but this torch sees no CUDA device"
                          f"{'' if torch.version.cuda else ' (it is a CPU build)'}",
                          "use --device cpu (or auto), or run on a machine with a GPU and a CUDA build of torch")
    return dev


def cpu_flags() -> dict[str, bool]:
    """Which bf16 matmul units this CPU has: AMX (~4x the fp32 rate in bf16) or avx512_bf16
    (~2.7x); neither (or no /proc/cpuinfo) means bf16 is emulated and slower than fp32."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = set(next(line for line in f if line.startswith("flags")).split(":")[1].split())
    except (OSError, StopIteration):
        flags = set()
    return {"amx_bf16": "amx_bf16" in flags, "avx512_bf16": "avx512_bf16" in flags}


def auto_precision(device: str) -> str:
    """``bf16`` where the device has bf16 matmul units (a CUDA GPU that supports bf16, a CPU
    with AMX or avx512_bf16), else ``fp32``."""
    dev = resolve_device(device)
    if dev.type == "cuda":
        return "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "fp32"
    if dev.type == "cpu":
        return "bf16" if any(cpu_flags().values()) else "fp32"
    return "fp32"

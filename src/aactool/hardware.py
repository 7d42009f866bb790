"""What this machine computes on: the device a run's ``device: auto`` means, what
``precision: auto`` means (fp32), whether its bf16 matmuls are fast (a warning where bf16 is
emulated), and the CPU's handling of float32 denormals."""
from __future__ import annotations

import warnings

import torch

from .errors import AacWarning, ConfigError

_PROBE = 1 << 20  # elements: far above torch's parallel grain, so every intra-op thread takes a share


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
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
    """What ``precision: auto`` trains in: ``fp32``, on every device. bf16 working copies are
    2.3x faster on a CPU with avx512_bf16, but on dmc:cheetah-run SAC in bf16 reached 62.7 +- 3.1
    at 30k samples against fp32's 116.3 +- 26.0 (3 seeds, docs/guides/precision.md): not as
    well as fp32 within seed noise, so bf16 is asked for, not chosen."""
    resolve_device(device)  # a device that cannot be had is named here, as before
    return "fp32"


def warn_if_bf16_emulated(device: torch.device, precision: str) -> None:
    """A warning when a CPU run asks for bf16 on a CPU with no bf16 matmul units: torch emulates
    them there, and a batched bf16 matmul ran ~90x slower than in fp32 (1.3 against 121 GFLOP/s
    at the learner's shape on a 2-core AMD EPYC with neither AMX nor avx512_bf16)."""
    if device.type == "cpu" and precision == "bf16" and not any(cpu_flags().values()):
        warnings.warn("precision bf16 on a CPU with no bf16 matmul units (neither AMX nor avx512_bf16): "
                      "torch emulates them, ~90x slower than fp32 here; use --precision auto or fp32 "
                      "(a bf16 run resumes in bf16: resume it on a CPU or GPU with bf16 units)",
                      AacWarning, stacklevel=2)


def flush_denormals() -> bool:
    """Treat float32 denormals as zero on this process's CPU threads (FTZ/DAZ), and say whether
    every torch intra-op thread does.

    A long run leaves Adam moments of dead units decaying into the denormal range (a quarter to
    a half of them after 200k steps on Newsvendor), where x86 arithmetic runs ~25x slower: the
    batched Adam step over those rows took 27.6 ms instead of 1.1 ms, which made a training step
    about 2x slower (docs/development/performance-log.md). Flushing them changes values below
    1.2e-38 only. The mode is per thread and a new thread inherits its creator's, so it holds on
    torch's worker threads only when set before torch's first parallel op: the CLI sets it
    first, the trainer and the Ray processes again (the main thread at least), and each gives the
    calling thread its mode back when it is done (:func:`restore_denormals`). False where the
    workers started before it (or the CPU has no such mode): training is then slower, not wrong."""
    return torch.set_flush_denormal(True) and _every_thread_flushes()


def main_thread_flushes() -> bool:
    """Whether the calling thread treats float32 denormals as zero now (one element: no worker)."""
    return _flushed(1)


def restore_denormals(flushed_before: bool) -> None:
    """Give the calling thread back the IEEE denormals it had before aactool flushed them (a
    library should not leave global processor state changed: e.g. hypothesis refuses to run
    under it). Worker threads torch started meanwhile keep the flush."""
    if not flushed_before:
        torch.set_flush_denormal(False)


def _every_thread_flushes() -> bool:
    return _flushed(_PROBE)


def _flushed(n: int) -> bool:
    # n copies of the smallest denormal, written as bits (a float scalar would itself be flushed
    # on the way in), multiplied (in parallel when n is large); the products read back as bits
    # too (a float comparison would read a kept denormal as 0 on a flushing thread)
    tiny = torch.ones(n, dtype=torch.int32).view(torch.float32)
    return bool((tiny * 1.0).view(torch.int32).count_nonzero() == 0)


def warn_if_denormals_kept(device: torch.device) -> None:
    """One warning per process when a CPU run's worker threads keep denormals (see
    :func:`flush_denormals`); none on a CPU without the mode, where nothing can be done."""
    if device.type == "cpu" and torch.set_flush_denormal(True) and not _every_thread_flushes():
        warnings.warn("torch's CPU worker threads started before aactool could flush float32 denormals, "
                      "which can make long CPU runs ~2x slower; call aactool.hardware.flush_denormals() "
                      "before other torch work (the `aac` command does)", RuntimeWarning, stacklevel=2)

"""Which device gives the benchmark's figures, and the batch sizes it times there.

    device_record()                          -> dict(platform, device_kind, count)
    batch_sizes(platform, quick, given=None) -> the Monte-Carlo batch sizes to time

The benchmark (:mod:`experiments.benchmark`) runs on JAX's default backend: a GPU when
JAX sees one (a CUDA build of jaxlib on a machine with a GPU), else the CPU. A CPU
times B = 1, 64 and 1024 scenarios, as every committed figure was; an accelerator also
B = 4096, 16384 and 65536, where a batch is large enough to fill it. Every section's
provenance and every batch row say which device gave the figure, so a file holding
figures of two machines is never read as one. Nothing in the test suite needs a GPU:
these functions are pure given the platform's name.
"""

from __future__ import annotations

CPU_BATCH_SIZES = (1, 64, 1024)
ACCELERATOR_BATCH_SIZES = (1, 64, 1024, 4096, 16384, 65536)
MAX_BATCH = 65536
TARGET_BATCH = 1024     # the benchmark's throughput targets (issue 6) are stated at B = 1024


def device_record(devices=None) -> dict:
    """The devices JAX computes on by default: platform ('cpu', 'gpu', ...), the first
    device's kind (e.g. 'cpu', 'NVIDIA H100 80GB HBM3') and how many there are."""
    import jax
    devices = jax.devices() if devices is None else devices
    first = devices[0]
    return dict(platform=first.platform, device_kind=str(getattr(first, "device_kind", "")),
                count=len(devices))


def batch_sizes(platform: str, quick: bool = False, given=None) -> tuple:
    """The batch sizes to time on a platform: given (a comma-separated string or a
    sequence of positive ints, at most MAX_BATCH each, TARGET_BATCH among them; ValueError
    naming what is wrong), else CPU_BATCH_SIZES on the CPU and ACCELERATOR_BATCH_SIZES
    elsewhere (quick: its smallest three and its largest)."""
    if given is not None:
        items = given.split(",") if isinstance(given, str) else list(given)
        sizes = []
        for item in items:
            text = str(item).strip()
            try:
                b = int(text)
            except ValueError:
                raise ValueError(f"--batch-sizes: {text!r} is not a whole number; give "
                                 "positive batch sizes, e.g. 1,64,1024") from None
            if not 1 <= b <= MAX_BATCH:
                raise ValueError(f"--batch-sizes: {b} is outside 1..{MAX_BATCH}")
            sizes.append(b)
        if TARGET_BATCH not in sizes:
            raise ValueError(f"--batch-sizes: {','.join(map(str, sizes)) or 'nothing'} lacks "
                             f"{TARGET_BATCH}, the size the throughput targets are stated at "
                             f"(add it, e.g. {TARGET_BATCH},65536)")
        return tuple(sorted(set(sizes)))
    if platform == "cpu":
        return CPU_BATCH_SIZES
    return (ACCELERATOR_BATCH_SIZES[:3] + ACCELERATOR_BATCH_SIZES[-1:] if quick
            else ACCELERATOR_BATCH_SIZES)

"""The benchmark on whichever device JAX computes on (issue 28, item 6): the batch sizes
it times there and the record of the device, checked without a GPU (the functions take
the platform's name)."""

import pytest

from experiments.devices import (ACCELERATOR_BATCH_SIZES, CPU_BATCH_SIZES, MAX_BATCH,
                                 batch_sizes, device_record)


def test_a_cpu_times_the_committed_sizes_and_a_gpu_up_to_65536():
    assert batch_sizes("cpu") == (1, 64, 1024) == CPU_BATCH_SIZES
    assert batch_sizes("cpu", quick=True) == (1, 64, 1024)
    assert batch_sizes("gpu") == ACCELERATOR_BATCH_SIZES
    assert max(batch_sizes("gpu")) == MAX_BATCH == 65536
    assert batch_sizes("gpu", quick=True) == (1, 64, 1024, 65536)
    assert batch_sizes("tpu") == ACCELERATOR_BATCH_SIZES


def test_given_sizes_win_sorted_and_once_on_any_platform():
    for platform in ("cpu", "gpu"):
        assert batch_sizes(platform, given="65536, 1024,1,1024") == (1, 1024, 65536)
        assert batch_sizes(platform, given=[1024, 8]) == (8, 1024)


@pytest.mark.parametrize("given, words", [
    ("1,64", "lacks 1024"),
    ("1024,100000", "outside 1..65536"),
    ("1024,0", "outside 1..65536"),
    ("1024,sixty", "'sixty' is not a whole number"),
    ("", "'' is not a whole number"),
])
def test_bad_sizes_are_refused_in_one_line(given, words):
    with pytest.raises(ValueError) as e:
        batch_sizes("cpu", given=given)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_the_device_record_names_this_machine():
    import jax
    rec = device_record()
    assert rec["platform"] == jax.devices()[0].platform
    assert rec["count"] == len(jax.devices())
    assert isinstance(rec["device_kind"], str)

    class Fake:   # what a CUDA device says, without one
        platform, device_kind = "gpu", "NVIDIA H100 80GB HBM3"
    assert device_record([Fake(), Fake()]) == dict(platform="gpu",
                                                   device_kind="NVIDIA H100 80GB HBM3",
                                                   count=2)


def test_the_benchmark_refuses_bad_sizes_before_jax_starts(capsys):
    from experiments import benchmark
    with pytest.raises(SystemExit) as e:
        benchmark.main(["--batch-sizes", "1,64", "--out", "/nonexistent/never.json"])
    assert e.value.code == 2
    assert "lacks 1024" in capsys.readouterr().err

"""Shared test set-up: one torch thread (tests run beside other work on 2 cores), quiet MuJoCo."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# `mbrl run` measures a fingerprint of the code before a run (seconds); the tests that check it
# turn it back on
os.environ.setdefault("MBRL_FINGERPRINT", "0")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

# make test collects the docstrings' examples in the same session (--doctest-modules): the two
# conftest files would then also be collected as doctest modules, both named "conftest" (an
# import mismatch). They hold no examples; their plugin role is untouched by this.
collect_ignore = ["conftest.py", "browser/conftest.py"]


def pytest_collection_modifyitems(config, items):
    """Skip tests marked ``gpu`` when no CUDA device is present."""
    if torch.cuda.is_available():
        return
    skip_gpu = pytest.mark.skip(reason="needs a CUDA device")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip_gpu)

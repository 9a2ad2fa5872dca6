"""Registers ``agents`` as a kernel package (:mod:`ffsm_gym.kernel_cache`); its ``__init__`` imports it first.

The cached kernels of ``agents`` then depend on its sources and on those of ``baselines`` and
``ffsm_gym``, which they inline (``baselines`` registers first: the layers in order).
"""

from pathlib import Path

import baselines._kernel_package  # noqa: F401  (the lower layer first)
from ffsm_gym.kernel_cache import register_kernel_package

register_kernel_package(Path(__file__).parent)

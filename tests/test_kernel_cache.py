"""The kernels' on-disk cache follows the sources they inline (``ffsm_gym.kernel_cache``).

numba keys a cached function on its own file, so a kernel that inlines a function of another module
keeps running the old machine code after that module changes. The oracle is a fresh process: a
kernel package of two modules (a cached kernel inlining a function of the other) is run, the inlined
function's constant is edited, and the kernel run again. Registered, it returns the new constant; not
registered (numba's own caching), the stale one, which is the bug the locator exists for.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

LIB = """
import numba

@numba.njit(cache=True, inline="always")
def constant():
    return {value}.0
"""
USER = """
import numba
from kpkg.lib import constant

@numba.njit(cache=True)
def kernel():
    return constant() + 0.0
"""
RUN = """
import sys
sys.path.insert(0, {root!r})
from ffsm_gym.kernel_cache import register_kernel_package
if {register}:
    register_kernel_package({package!r})
from kpkg.user import kernel
print(kernel())
"""


def _run(root, register: bool) -> float:
    code = textwrap.dedent(RUN.format(root=str(root), package=str(root / "kpkg"), register=register))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120)
    return float(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("register", [True, False])
def test_a_cached_kernel_sees_a_change_of_what_it_inlines_only_when_its_package_is_registered(
        tmp_path, register):
    package = tmp_path / "kpkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "user.py").write_text(USER)
    (package / "lib.py").write_text(LIB.format(value=1))
    assert _run(tmp_path, register) == 1.0
    (package / "lib.py").write_text(LIB.format(value=2))
    assert _run(tmp_path, register) == (2.0 if register else 1.0)


def test_the_project_packages_are_kernel_packages_in_layer_order():
    import agents  # noqa: F401
    from ffsm_gym import kernel_cache

    assert kernel_cache.INSTALLED
    assert [p.name for p in kernel_cache._ROOTS[:3]] == ["ffsm_gym", "baselines", "agents"]

"""Every shoal process asks numpy to skip its AVX-512 kernels, so runs compute the same bits on any x86 CPU."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from simhub import determinism

PROBE = """
import json, os, sys
import {module}
from simhub import determinism
print(json.dumps({{"env": os.environ.get("NPY_DISABLE_CPU_FEATURES"), "check": determinism.check()}}))
"""


def _probe(module: str, env: dict | None = None) -> dict:
    code = PROBE.format(module=module)
    base = {k: v for k, v in os.environ.items() if k != determinism.ENV}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**base, **(env or {})},
                         check=True, timeout=60)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", ["shoal", "simhub", "agents", "tracker", "replay", "shoal.cli"])
def test_importing_any_shoal_package_first_turns_numpy_s_avx512_targets_off(module):
    seen = _probe(module)
    assert seen["env"] == " ".join(determinism.avx512_targets())
    assert seen["check"] is None


def test_a_user_s_own_setting_is_kept():
    assert _probe("simhub", env={determinism.ENV: "X86_V3"})["env"] == "X86_V3"


def test_the_targets_are_named_as_the_installed_numpy_names_them():
    import numpy

    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__ as dispatch
    except ImportError:
        pytest.skip(f"numpy {numpy.__version__} does not list its dispatch targets there")
    assert set(determinism.avx512_targets()) & set(dispatch), (determinism.avx512_targets(), dispatch)


def test_the_test_process_itself_has_them_off():
    """conftest imports simhub.determinism before anything imports numpy (the golden recordings verify in-process)."""
    assert os.environ.get(determinism.ENV) and determinism.check() is None


def test_where_numpy_came_first_on_an_avx512_cpu_verify_is_told_why_bits_may_differ(monkeypatch):
    umath = pytest.importorskip("numpy._core._multiarray_umath")
    target = determinism.avx512_targets()[0]
    monkeypatch.setitem(umath.__cpu_features__, target, True)  # as on a CPU with AVX-512, numpy imported first
    reason = determinism.check()
    assert reason is not None and target in reason and determinism.ENV in reason

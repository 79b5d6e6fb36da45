import subprocess
import sys

import pytest


def _run(code: str, env_extra: dict | None = None) -> subprocess.CompletedProcess:
    import os

    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    env.update(env_extra or {})
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )


@pytest.mark.parametrize(
    ("code", "env", "late"),
    [
        ("import flexgrasp, torch", {}, False),
        ("import torch, flexgrasp", {}, True),
        ("import torch, flexgrasp", {"GOMP_SPINCOUNT": "5000"}, False),
    ],
)
def test_the_spin_count_is_set_before_torch_or_a_search_says_it_came_too_late(code, env, late):
    """``import flexgrasp`` sets torch's OpenMP spin count before torch loads; where torch
    came first (and the user set none) a search's model loading warns, with what to do."""
    check = (
        f"{code}; import os, warnings, flexgrasp.openmp as o\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    o.warn_if_spinning(2); o.warn_if_spinning(1)\n"
        "print(o.SPIN_SET_TOO_LATE, os.environ['GOMP_SPINCOUNT'], len(w))\n"
        "print(w[0].message if w else '')"
    )
    done = _run(check, env)
    assert done.returncode == 0, done.stderr
    flag, spin, warned = done.stdout.splitlines()[0].split()
    assert flag == str(late) and int(warned) == int(late)
    assert spin == env.get("GOMP_SPINCOUNT", "10000")
    if late:
        assert "import flexgrasp first" in done.stdout

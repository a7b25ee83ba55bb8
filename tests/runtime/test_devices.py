"""One JAX CPU device per core (runtime/devices.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import pytest

from hdsl.runtime import devices

_PROBE = """
import json, sys
from hdsl.runtime import devices
asked = devices.use_cpu_cores()
import jax
print(json.dumps({"asked": asked, "count": jax.device_count(), "cores": devices.cpu_cores()}))
"""


def _probe(**env):
    base = {k: v for k, v in os.environ.items()
            if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS", devices.ENV)}
    run = subprocess.run([sys.executable, "-c", _PROBE], env=dict(base, JAX_PLATFORMS="cpu", **env),
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_one_device_per_core_by_default():
    got = _probe()
    assert got["asked"] == got["cores"] == got["count"]


def test_the_count_can_be_chosen():
    assert _probe(HDSL_CPU_DEVICES="3") == {"asked": 3, "count": 3, "cores": devices.cpu_cores()}


def test_a_choice_made_for_jax_is_left_alone():
    assert _probe(JAX_NUM_CPU_DEVICES="2", HDSL_CPU_DEVICES="3")["count"] == 2
    got = _probe(XLA_FLAGS="--xla_force_host_platform_device_count=2")
    assert got["asked"] is None and got["count"] == 2


def test_too_late_once_jax_runs():
    jax.numpy.zeros(1).block_until_ready()  # this process's backends are running
    assert devices.use_cpu_cores(4) is None
    assert jax.device_count() == 1


@pytest.mark.parametrize("raw", ["0", "-2", "two", "1.5"])
def test_a_bad_count_is_refused(raw):
    with pytest.raises(devices.DeviceConfigError, match="HDSL_CPU_DEVICES"):
        devices.requested_cpu_devices({devices.ENV: raw})
    assert devices.requested_cpu_devices({devices.ENV: " "}) == devices.cpu_cores()

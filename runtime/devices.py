"""Where the simulator runs: one JAX CPU device per core, asked for before JAX starts.

XLA's CPU backend runs one compiled program on one thread (its elementwise
loops are not split over cores), and by default JAX makes a single CPU device.
The simulator spreads its work list over every local device
(runtime/sim.py, evaluate_population), so asking JAX for one CPU device per
core makes a population evaluation use every core, with the same results
(outcomes do not depend on the number of devices).

The count must be fixed before JAX initialises its backends (the first array
operation): `use_cpu_cores` is called by the commands that simulate and by the
benchmarks, first thing. It does nothing when the user has chosen already
(JAX_NUM_CPU_DEVICES, or XLA_FLAGS with --xla_force_host_platform_device_count)
or when JAX is already running. HDSL_CPU_DEVICES=N asks for N devices
(1: a single device, JAX's default). On a GPU or TPU machine the CPU devices
are not the default backend and this changes nothing.
"""

from __future__ import annotations

import os

from hdsl.dsl.errors import UserError

ENV = "HDSL_CPU_DEVICES"
_XLA_FLAG = "xla_force_host_platform_device_count"


class DeviceConfigError(UserError, ValueError):
    """HDSL_CPU_DEVICES is not a positive integer."""


def cpu_cores() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def requested_cpu_devices(environ=None) -> int:
    """The CPU device count to ask for: HDSL_CPU_DEVICES if set, else one per core."""
    environ = os.environ if environ is None else environ
    raw = environ.get(ENV)
    if raw is None or raw.strip() == "":
        return cpu_cores()
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise DeviceConfigError(f"{ENV}={raw!r}: expected a positive integer (the number of CPU devices)")
    return n


def use_cpu_cores(n: int | None = None) -> int | None:
    """Ask JAX for n CPU devices (default: requested_cpu_devices()).

    Returns the count asked for, or None where nothing was changed: the user set
    JAX_NUM_CPU_DEVICES or the XLA flag, or JAX's backends are already running."""
    if "JAX_NUM_CPU_DEVICES" in os.environ or _XLA_FLAG in os.environ.get("XLA_FLAGS", ""):
        return None
    n = requested_cpu_devices() if n is None else n
    if n < 1:
        raise DeviceConfigError(f"the number of CPU devices must be >= 1, not {n}")
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # backends already initialised: too late to change
        return None
    return n

"""Helpers of the kernel tests: a jitted caller of a plain function, random test vectors."""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

import numba

from fcu.vehicle import Vehicle
from sitl import plant as sp


def jitted(fn: Callable[..., Any]) -> Any:
    """A jitted wrapper that calls the plain function fn (compiled through register_jitable,
    sitl.kernels.compiled): the compiled path of the very function the interpreter runs."""
    g = {"fn": fn}
    exec("def call(*a):\n    return fn(*a)\n", g)  # noqa: S102 - a fixed, local wrapper
    return numba.njit(g["call"])


def gauss_vec(rng: random.Random, n: int, s: float = 1.0) -> tuple[float, ...]:
    """n independent N(0, s^2) floats."""
    return tuple(rng.gauss(0.0, s) for _ in range(n))


def plant_constants(veh: Vehicle, attitude_only: bool, h_us: int = 1000
                    ) -> tuple[sp.PlantConfig, sp.Plant, tuple[float, ...]]:
    """A plant of veh at the step h_us (us) and its rk4_step constants (sp.step_constants)."""
    cfg = sp.PlantConfig.from_vehicle(veh, attitude_only=attitude_only)
    plant = sp.Plant(cfg, h_us)
    return cfg, plant, sp.step_constants(cfg, plant.h, plant.rotor_torque, plant.J_inv,
                                         plant._lag_half, plant._lag_full)

"""The notes' item 6 in the plain 1-D loop: Impc near NVTS's stability margin.

/work/shared/notes/paper-equations.md item 6: k_e 1.2e4 N/m, T_R 7.5 ms, 4 ms
sensor, F_d 10 N, 1 N at 20 Hz plus 0.65 N white noise; NVTS 1.93 N -> Impc
1.23 N (paper Group 4 case c: 1.90 -> 1.37 N), std of the sensed force over
t >= 40 s. The Xmate gains of ``nvts_xmate7pro.yaml`` / ``nvts_impc_xmate7pro.yaml``.

Measured (seeds 1-4, 60 s): NVTS 1.85-1.99 N. Impc with I_imp the sum over the
10 samples of |F_p(i) - F_d| 1.22-1.25 N (ratio 0.64); with the yaml's a1 as
written (10 x |window mean - F_d|) 1.77-1.88 N (ratio 0.95). The vibration's
entry does not matter in this kinematic plant: in the sensor reading only or as
a surface displacement d/k_e the controller sees the same F_c + d (identical
sensed std); white noise per 4 ms sample, per 1 ms step or band-limited to
100 Hz move the stds by < 0.1 N. 93 % of NVTS's variance is a lightly damped
~68 Hz loop mode that B = 380 damps (1.99 -> 1.17 N with B_p fixed at 380);
a 10-sample (40 ms) window mean averages that mode out, so the a1-as-written
I_imp stays near I_S1 and B(t) near 306.
"""

from __future__ import annotations

from dataclasses import asdict
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ctrl_loop import run_loop

from services.controller import ControlTask, make
from services.controller.core import ControllerConfig
from services.controller.nvts_impc import NvtsImpcController

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "controllers"
DURATION_S = 60.0
STEADY_FROM_S = 40.0
T_P_MS = 4
SEEDS = (1, 2)


def _config(name: str) -> tuple[str, dict[str, Any]]:
    cfg = ControllerConfig.from_mapping(yaml.safe_load((CONFIGS / f"{name}.yaml").read_text()))
    return cfg.type, dict(asdict(cfg.params))


def _vibration(seed: int) -> np.ndarray:
    """1 N at 20 Hz plus 0.65 N white noise drawn per 4 ms sample, one value per ms."""
    j = np.arange(round(DURATION_S * 1000) + 1)
    noise = np.random.default_rng(seed).normal(0.0, 0.65, len(j) // T_P_MS + 1)
    return np.sin(2.0 * np.pi * 20.0 * j * 1e-3) + noise[j // T_P_MS]


@cache
def _sensed_std(variant: str, seed: int) -> tuple[float, float]:
    """(std of the sensed force over t >= 40 s, final I_imp or 0) of one run."""
    if variant == "nvts":
        typ, params = _config("nvts_xmate7pro")
    else:
        typ, params = _config("nvts_impc_xmate7pro")
        params["impact_integrand"] = {"impc_sample": "sample", "impc_mean": "window_mean"}[variant]
    ctrl = make(typ, params, ControlTask(desired_force_N=10.0))
    r = run_loop(ctrl, duration_s=DURATION_S, t_p_ms=T_P_MS, k_e_N_per_m=1.2e4, T_R_s=0.0075,
                 start_height_m=0.0005, disturbance_N=_vibration(seed),
                 disturbance_entry="sensor")
    sensed = np.array([o.pressing_force_N for o in r.outputs])
    steady = sensed[round(STEADY_FROM_S * 1000 / T_P_MS):]
    assert abs(steady.mean() - 10.0) < 0.15
    impact = ctrl.impact if isinstance(ctrl, NvtsImpcController) else 0.0
    return float(steady.std()), impact


@pytest.mark.parametrize("seed", SEEDS)
def test_nvts_runs_near_its_margin_as_in_the_notes(seed: int) -> None:
    std, _ = _sensed_std("nvts", seed)
    assert 1.75 <= std <= 2.15  # notes: 1.93 N


@pytest.mark.parametrize("seed", SEEDS)
def test_impc_with_per_sample_impact_lowers_std_as_in_the_notes(seed: int) -> None:
    nvts, _ = _sensed_std("nvts", seed)
    impc, impact = _sensed_std("impc_sample", seed)
    assert 1.10 <= impc <= 1.40  # notes: 1.23 N
    # Fails if Impc stops acting (B held at B_p = 300 gives exactly the NVTS run).
    assert impc <= 0.72 * nvts
    assert impact > 1.5


@pytest.mark.parametrize("seed", SEEDS)
def test_impc_with_a1_as_written_barely_acts_here(seed: int) -> None:
    """The yaml's window-mean I_imp: a 5 % reduction, not the notes' 36 %."""
    nvts, _ = _sensed_std("nvts", seed)
    impc, _ = _sensed_std("impc_mean", seed)
    assert 0.85 * nvts <= impc < nvts


def test_zero_disturbance_is_the_plain_loop() -> None:
    typ, params = _config("nvts_xmate7pro")
    kw: dict[str, Any] = dict(duration_s=2.0, t_p_ms=T_P_MS, k_e_N_per_m=1.2e4, T_R_s=0.0075,
                              start_height_m=0.0005)
    plain = run_loop(make(typ, params, ControlTask()), **kw)
    for entry in ("sensor", "surface"):
        zero = run_loop(make(typ, params, ControlTask()), **kw, disturbance_N=np.zeros(2001),
                        disturbance_entry=entry)
        assert np.array_equal(zero.force_N, plain.force_N)
        assert zero.outputs == plain.outputs


def test_disturbance_must_cover_the_run() -> None:
    typ, params = _config("nvts_xmate7pro")
    with pytest.raises(ValueError, match="disturbance_N"):
        run_loop(make(typ, params, ControlTask()), duration_s=1.0, t_p_ms=T_P_MS,
                 disturbance_N=np.zeros(1000))

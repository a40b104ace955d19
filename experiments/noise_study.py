"""The paper's central claim under sensor noise: fewer feedbacks, less harm from noise.

White Gaussian noise, sampled once per integration step, is added to the measured X
(both controllers use it), Xdot, Ia and dIa/dt (only the conventional bound uses
them). Level 1 means sigma_X = 0.1 mm, sigma_Xdot = 1 mm/s, sigma_Ia = 10 mA,
sigma_dIa/dt = 10 A/s; the levels scale all four together. Chatter is the RMS of the
step-to-step change of the applied voltage, V.
"""

from __future__ import annotations


import jaxvcs
from experiments.cases import CASES, run_case

BASE = dict(noise_x=1e-4, noise_xd=1e-3, noise_ia=1e-2, noise_ia_dot=10.0)
LEVELS = (0.0, 1.0, 3.0, 10.0, 30.0)
CONTROLLERS = ("sim1_conventional", "sim2_legendre")


def noise_study(progress=print, levels=LEVELS, seed=0):
    """Rows: controller case, level, Cf, chatter (V), peak commanded voltage."""
    rows = []
    for name in CONTROLLERS:
        case = CASES[name]
        cfg = case.config(noise=True)
        for level in levels:
            sc = jaxvcs.paper_scenario(seed=seed, **{k: v * level for k, v in BASE.items()},
                                       **dict(case.scenario))
            params = jaxvcs.paper_params(cfg, gains=jaxvcs.paper_gains(**dict(case.gains)),
                                         scenario=sc)
            m, _ = run_case(case, cfg, params)
            rows.append(dict(case=name, level=level, cf=m["cf"], chatter_rms=m["chatter_rms"],
                             v_cmd_peak=m["v_cmd_peak"],
                             saturated_fraction=m["saturated_fraction"]))
            progress(f"  noise {name:20s} level {level:5g}: Cf {m['cf']:.5f} "
                     f"chatter {m['chatter_rms']:.3f} V")
    return rows

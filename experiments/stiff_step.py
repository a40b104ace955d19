"""The step beyond RK4's L/R limit: how large a step the exponential integrator holds.

    python -m experiments.stiff_step [--dts 2e-3,3e-3,4e-3,5e-3] [--n 256]

For each step, Cf of the exponential integrator (``Config(integrator="etdrk4")``)
against a converged reference (RK4, float64, at most a quarter of RK4's default
1 ms step, and a quarter of the step where RK4 would be unstable), on

* the paper's cases that the Legendre-type controllers run (Simulation 2 with 11
  terms, gamma = 8000, increased uncertainty, no robust term; Simulation 3), and
* ``n`` robustness scenarios whose inductance goes down to a quarter of Table 3's
  (``SMALL_L``: the ``robustness`` preset with l_scale ~ U[0.25, 1.2]; RK4's limit there
  is 0.46 ms, so RK4 at 1 ms diverges on them).

A step "holds" when every case and every scenario is within 0.1 % and none fails.
Writes ``results/stiff_step.json`` (only with ``--out``; the benchmark calls
:func:`accuracy` itself).
"""

from __future__ import annotations

import argparse
import time

ACCURACY_LIMIT = 1e-3
REFERENCE_DT = 2.5e-4
PAPER_CASES = ("sim2_legendre", "sim2_gamma_8000", "sim2_increased_uncertainty",
               "sim2_no_robust_term", "sim3_adaptive_jacobian")


def small_l_distribution() -> dict:
    from jaxvcs.scenarios import preset
    dist = preset("robustness")
    dist["description"] = "robustness preset with L down to 0.25 of Table 3"
    dist["l_scale"] = {"uniform": [0.25, 1.2]}
    return dist


def _paper_batches():
    """{config key: (Config, template, gains batch, scenario batch, names)}."""
    import jax
    import numpy as np
    from experiments.cases import CASES
    groups = {}
    for name in PAPER_CASES:
        case = CASES[name]
        cfg = case.config(record="summary")
        key = (cfg.controller, cfg.basis, cfg.n_terms)
        p = case.params(cfg)
        groups.setdefault(key, (cfg, p, [], [], []))
        g = groups[key]
        g[2].append(p.gains)
        g[3].append(p.scenario)
        g[4].append(name)
    out = {}
    for key, (cfg, p, gains, scen, names) in groups.items():
        stack = lambda xs: jax.tree_util.tree_map(lambda *v: np.stack([np.asarray(a) for a in v]), *xs)
        out[key] = (cfg, p, stack(gains), stack(scen), names)
    return out


def _cf(template, gains, scenarios, config, dtype):
    import numpy as np
    from jaxvcs.montecarlo import run_batch
    from jaxvcs.params import tree_astype
    import jax
    n = len(np.asarray(scenarios.jhat_scale))
    template = tree_astype(template, dtype)
    leaves = [np.asarray(v) for v in jax.tree_util.tree_leaves(gains)]
    if all(np.all(v == v[:1]) for v in leaves):
        # One set of gains for the whole batch (run_batch rolls every scenario with it).
        one = jax.tree_util.tree_map(lambda v: np.asarray(v)[0], gains)
        res = run_batch(template, scenarios, config, chunk_size=n, gains=one)
        return np.asarray(res.metrics["cf"], float), np.asarray(res.failed)
    # Each paper case has its own gains: one scenario per call (same shapes, one compile).
    cf, failed = [], []
    for i in range(n):
        pick = lambda tree: jax.tree_util.tree_map(lambda v: np.asarray(v)[i:i + 1], tree)
        one = jax.tree_util.tree_map(lambda v: np.asarray(v)[i], gains)
        res = run_batch(template, pick(scenarios), config, chunk_size=1, gains=one)
        cf.append(float(np.asarray(res.metrics["cf"])[0]))
        failed.append(bool(np.asarray(res.failed)[0]))
    return np.asarray(cf), np.asarray(failed)


def accuracy(dts, n: int = 256, integrator: str = "etdrk4", log=print) -> dict:
    """Cf errors of ``integrator`` at each step in ``dts`` (float64; see module docs)."""
    import jax.numpy as jnp
    import numpy as np
    from jaxvcs.paper import paper_params
    from jaxvcs.params import Config
    from jaxvcs.scenarios import sample_scenarios
    import jaxvcs

    t0 = time.perf_counter()
    sets = dict(_paper_batches())
    cfg_leg = Config(controller="legendre", record="summary")
    sc = sample_scenarios(small_l_distribution(), n, seed=0)
    g = jaxvcs.paper_gains()
    gains = __import__("jax").tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (n,)), g)
    sets["small_l_robustness"] = (cfg_leg, paper_params(cfg_leg), gains, sc,
                                  [f"robustness small-L #{i}" for i in range(n)])
    refs = {}
    for key, (cfg, tpl, gains, scen, names) in sets.items():
        ref_dt = REFERENCE_DT if key != "small_l_robustness" else REFERENCE_DT / 2
        refs[key], failed = _cf(tpl, gains, scen, cfg.replace(dt=ref_dt, integrator="rk4"),
                                jnp.float64)
        assert not failed.any(), f"reference failed on {key}"
        log(f"  reference {key}: RK4 dt = {ref_dt:g} s ({time.perf_counter() - t0:.0f} s)")
    rows = []
    for dt in dts:
        row = dict(dt=dt, integrator=integrator, sets={})
        worst = 0.0
        n_failed = 0
        for key, (cfg, tpl, gains, scen, names) in sets.items():
            cf, failed = _cf(tpl, gains, scen, cfg.replace(dt=dt, integrator=integrator),
                             jnp.float64)
            err = np.abs(cf / refs[key] - 1)
            err = np.where(failed, np.inf, err)
            i = int(np.argmax(err))
            label = key if isinstance(key, str) else "/".join(map(str, key))
            row["sets"][label] = dict(max_rel_error=float(err[i]), worst=names[i],
                                      failed=int(failed.sum()), n=len(names),
                                      errors={nm: float(e) for nm, e in zip(names, err)}
                                      if len(names) <= 8 else None)
            worst = max(worst, float(err[i]))
            n_failed += int(failed.sum())
        row.update(max_rel_error=worst, failed=n_failed,
                   holds=bool(worst <= ACCURACY_LIMIT and n_failed == 0))
        rows.append(row)
        log(f"  {integrator} dt = {dt:g} s: worst |Cf/Cf_ref - 1| = {worst:.2e}, failed "
            f"{n_failed}, {'holds' if row['holds'] else 'does NOT hold'} "
            f"({time.perf_counter() - t0:.0f} s)")
    holding = [r["dt"] for r in rows if r["holds"]]
    return dict(rows=rows, largest_step_holding=max(holding) if holding else None,
                limit=ACCURACY_LIMIT, n_robustness=n,
                distribution=small_l_distribution(), reference_dt=REFERENCE_DT)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dts", default="2e-3,3e-3,4e-3,5e-3")
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--integrator", default="etdrk4")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    from jaxvcs.xla_flags import use_host_devices, use_multi_output_fusion
    use_multi_output_fusion()
    use_host_devices()
    import jax
    jax.config.update("jax_enable_x64", True)
    res = accuracy([float(x) for x in args.dts.split(",")], args.n, args.integrator)
    print("largest step holding 0.1 %:", res["largest_step_holding"])
    if args.out:
        from jaxvcs.io import atomic_write_json
        atomic_write_json(args.out, res)


if __name__ == "__main__":
    main()

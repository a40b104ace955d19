"""Gradient-free tuners on the same objective and the same rollout budget.

* ``cmaes``: CMA-ES from the ``cma`` package (Hansen's reference implementation), in
  z = log(gains), box-constrained, started at the paper's gains with step ``sigma0``.
* ``random``: a seeded (1+1) random search: a normal step of size sigma around the
  incumbent, kept if it lowers the loss; sigma follows the 1/5th success rule.

Both see the loss of :mod:`tuning.objective` on the same training batch as the gradient
tuner (each evaluation = one rollout per training scenario), and both keep the best
*feasible* candidate (no failure, hard peak commanded voltage <= v_limit). The budget is
counted in scenario rollouts: ``evaluations * batch``; give it the gradient tuner's number
of iterations to compare at equal rollouts (a forward-mode gradient costs more than a
rollout: the wall times are reported beside).
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from tuning.params import GainSpace

METHODS = ("cmaes", "random")


def available_methods() -> tuple[str, ...]:
    try:
        import cma  # noqa: F401
        return METHODS
    except ImportError:
        return ("random",)


def _record(history, z, loss, aux, t0, space, v_limit):
    loss = float(loss)
    aux = {k: np.asarray(v).item() for k, v in aux.items()}
    feasible = (math.isfinite(loss) and int(aux.get("n_failed", 0)) == 0
                and float(aux.get("constraint", -np.inf)) <= v_limit)
    row = dict(evaluation=len(history) + 1, loss=loss if math.isfinite(loss) else str(loss),
               z=np.asarray(z, float).tolist(), gains=space.as_dict(z), feasible=feasible,
               seconds=time.perf_counter() - t0, **{f"aux_{k}": v for k, v in aux.items()})
    history.append(row)
    return row


def _best(history):
    feas = [h for h in history if h["feasible"]]
    if not feas:
        return None
    return min(feas, key=lambda h: h["loss"])


def search(evaluate: Callable, z0, space: GainSpace, evaluations: int, *,
           method: str = "cmaes", seed: int = 0, sigma0: float = 0.3,
           v_limit: float = 40.0, progress: Callable[[dict], None] | None = None) -> dict:
    """Minimize ``evaluate(z) -> (loss, aux)`` with a gradient-free method.

    Args:
      evaluate: loss and aux (``constraint``, ``n_failed``) at z, e.g. the jitted
        evaluator of :func:`tuning.objective.make_evaluator` bound to the training batch.
      z0: start (log gains). space: the box. evaluations: budget (loss evaluations).
      method: ``cmaes`` | ``random``. seed: the method's random seed.
      sigma0: initial step in log-gain units (0.3: about 35 %).

    Returns:
      dict(method, seed, sigma0, evaluations, z_best, gains_best, best_evaluation,
      best_loss, best_feasible, history, wall_s).
    """
    if method not in METHODS:
        raise ValueError(f"baseline method {method!r}: must be one of {METHODS}")
    if not (isinstance(evaluations, int) and evaluations >= 1):
        raise ValueError(f"baseline evaluations = {evaluations!r}: must be an int >= 1")
    lo, hi = space.z_lower, space.z_upper
    z0 = space.project(np.asarray(z0, float))
    history: list = []
    t_start = time.perf_counter()

    def ev(z):
        t0 = time.perf_counter()
        loss, aux = evaluate(np.asarray(z, float))
        row = _record(history, z, loss, aux, t0, space, v_limit)
        if progress is not None:
            progress(row)
        loss = float(loss)
        # an infeasible candidate is not excluded from CMA's ranking (its loss carries the
        # voltage penalty); a non-finite one is ranked last
        return loss if math.isfinite(loss) else 1e30

    if method == "cmaes":
        import cma
        opts = dict(bounds=[lo.tolist(), hi.tolist()], seed=int(seed) + 1, verbose=-9,
                    maxfevals=evaluations)
        es = cma.CMAEvolutionStrategy(z0.tolist(), sigma0, opts)
        while len(history) < evaluations and not es.stop():
            cands = es.ask()
            cands = cands[:evaluations - len(history)]
            vals = [ev(c) for c in cands]
            if len(vals) < es.popsize:
                break
            es.tell(cands, vals)
    else:
        rng = np.random.default_rng([int(seed), 11])
        sigma = sigma0
        inc_z, inc_loss = z0, ev(z0)
        while len(history) < evaluations:
            cand = np.clip(inc_z + sigma * rng.standard_normal(space.size), lo, hi)
            loss = ev(cand)
            if loss < inc_loss:
                inc_z, inc_loss = cand, loss
                sigma *= math.exp(0.8)     # 1/5th rule: grow on success ...
            else:
                sigma *= math.exp(-0.2)    # ... shrink on failure (balanced at 1/5)
    best = _best(history)
    if best is None:
        last = history[-1]
        z_best, it, loss_b = np.asarray(last["z"]), last["evaluation"], last["loss"]
    else:
        z_best, it, loss_b = np.asarray(best["z"]), best["evaluation"], best["loss"]
    return dict(method=method, seed=seed, sigma0=sigma0, evaluations=len(history),
                z_best=z_best.tolist(), gains_best=space.as_dict(z_best),
                best_evaluation=it, best_loss=loss_b, best_feasible=best is not None,
                history=history, wall_s=time.perf_counter() - t_start)


__all__ = ["METHODS", "available_methods", "search"]

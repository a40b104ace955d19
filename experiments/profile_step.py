"""Where the time of one closed-loop step goes, and how close to the CPU's arithmetic limit.

    python -m experiments.profile_step [--batch 1024] [--quick] [--out FILE | --publish]

Float32, the Legendre controller (11 terms), ``batched(Config(record="summary"))``, the
Monte-Carlo kernel's layout: template unbatched, gains and B "robustness" scenarios batched.

* step: a whole 6 s rollout (``jit(vmap(rollout))``, RK4) / (B * n_steps).
* rhs: one right-hand side ``rhs_scalar`` (an RK4 step calls it 4 times), and its pieces,
  each by the library's own scalar-form functions, in the order ``_rhs_sf_body`` calls them:
  kinematics (joint trig, frames, both Jacobians, X_dot), dynamics (D, C qd + G, the
  reflected inertia and the Cholesky solve for qdd), basis (``basis_sf``, 11 Legendre
  terms), controller (``control_sf``: voltage law and dP/dt, less the basis, which it
  calls itself), motor (saturation and the electrical equation dIa/dt). glue = rhs less
  the sum of the pieces (reference, materialization, fusion across piece boundaries).

Each piece is a K-iteration ``fori_loop``, vmapped over the B scenarios and jitted (the
loop inside the vmap, as the rollout's scan is), whose inputs each iteration are the start
values plus EPS * (sum of the previous outputs), so XLA can neither hoist nor drop it,
less the same loop with the piece taken out (identity). Times: ``time.process_time``
(CPU seconds of this process: the machine is shared), best of --repeat runs, in ns per
scenario evaluation (per scenario-step for the step). flops and transcendentals per evaluation:
XLA's ``cost_analysis()`` of one unlooped vmapped call / B; with the time, GFLOP/s and the
fraction of a nominal single-core peak read from /proc/cpuinfo (assumptions printed).
"""

import argparse
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import jaxvcs  # noqa: E402
from jaxvcs.control.bases import basis_sf  # noqa: E402
from jaxvcs.sim.closed_loop import (Continuous, batched, initial_state, prepare,  # noqa: E402
                                    rhs_scalar, rollout, scalar_state, step_scalar)
from jaxvcs.control.controllers import basis_robust  # noqa: E402
from jaxvcs.control.controllers.common import Measurement, Model  # noqa: E402
from jaxvcs.model.dynamics import mass_matrix_sf, rnea_sf  # noqa: E402
from jaxvcs.jobs.io import atomic_write_json, provenance  # noqa: E402
from jaxvcs.model.kinematics import jacobian_sf, joint_trig, origins_sf, rotations_sf  # noqa: E402
from jaxvcs.model.motor import acceleration_solve_sf, current_rate_sf, saturate_sf  # noqa: E402
from jaxvcs.sim.params import tree_astype  # noqa: E402
from jaxvcs.control.reference import disturbance_sf  # noqa: E402
from jaxvcs.model.smallmat import to_list  # noqa: E402
from jaxvcs.studies.scenarios import sample_scenarios  # noqa: E402
from jaxvcs.model.smallmat import materialize, materialize_clock, mvec, smul  # noqa: E402
from jaxvcs.jobs.run_folder import add_script_options, script_output

CFG = batched(jaxvcs.Config(controller="legendre", record="summary"))
DTYPE = jnp.float32
T0 = 1.0       # s: inside the gain ramp, before the disturbance; values do not change the cost
EPS = 1e-9     # feedback weight: a data dependence, numerically (almost) no change
DT_LOOP = 1e-6 # the loop clock advances, so the time-dependent parts are not invariant


# --------------------------------------------------------------------------- the pieces
# f(p, prep, x, t) on one scenario in scalar form (lists of scalars), as _rhs_sf_body.

def kinematics(p, prep, x, t):
    jt = prep.joint_types
    with materialize_clock(t):
        trig = materialize(joint_trig(jt, prep.table_nom, x["q"]))
        rots = rotations_sf(prep.table_true, trig)   # shared trig: true_plant scales only a
        origins = origins_sf(prep.table_true, trig, rots)
        rots, origins = materialize((rots, origins))
        j_true = jacobian_sf(jt, rots, origins)
        x_dot = mvec(j_true, x["qd"])
        j_nom = jacobian_sf(jt, rots, origins_sf(prep.table_nom, trig, rots))
        j_true, x_dot, j_nom = materialize((j_true, x_dot, j_nom))
    return dict(rots=rots, origins=origins, pos=origins[-1], j_true=j_true, x_dot=x_dot,
                j_nom=j_nom)


def dynamics(p, prep, x, t):
    jt, m = prep.joint_types, prep.motors
    with materialize_clock(t):
        d = materialize(mass_matrix_sf(jt, prep.inertials, x["rots"], x["origins"],
                                       CFG.dynamics))
        bias = materialize(rnea_sf(jt, prep.inertials, x["rots"], x["origins"], x["qd"],
                                   [0.0] * len(x["qd"]), prep.gravity, CFG.dynamics))
        return acceleration_solve_sf(m, d, x["ia"], x["qd"], bias)


def basis(p, prep, x, t):
    return basis_sf(CFG.basis, x["s"], CFG.n_terms)


def controller(p, prep, x, t):
    with materialize_clock(t):
        return basis_robust.control_sf(CFG, p, x["coeffs"], x["meas"]._replace(t=t),
                                       x["model"])[:2]


def motor(p, prep, x, t):
    v = saturate_sf(x["v_cmd"], prep.v_max)
    return v, current_rate_sf(prep.motors, x["ia"], x["qd"], v, x["phi"])


def rhs(p, prep, x, t):
    return rhs_scalar(CFG, p, prep, x["x"], t, x["ia_dot_meas"], None, x["phi"])


def step(p, prep, x, t):
    return step_scalar(CFG, p, prep, x["state"], t)


def setup(tpl, g, s, t):
    """Every piece's inputs at the initial state and t = T0, one scenario."""
    p = tpl._replace(gains=g, scenario=s)
    prep = prepare(p)
    assert prep.shared_trig  # what kinematics() above assumes, as _rhs_sf_body does
    st = scalar_state(initial_state(p, CFG))
    kin = kinematics(p, prep, dict(q=st.q, qd=st.qd), t)
    xd, xd_dot, xd_ddot = (to_list(v) for v in p.task.evaluate(t))
    model = Model(jhat=[[smul(s.jhat_scale, v) for v in row] for row in kin["j_nom"]],
                  krhat=prep.krhat, j_true=kin["j_true"], kr_true=prep.kr_true, xd=xd,
                  xd_dot=xd_dot, xd_ddot=xd_ddot)
    meas = Measurement(t=None, q=st.q, qd=st.qd, x=kin["pos"], x_dot=kin["x_dot"], ia=st.ia,
                       ia_dot=None)   # t: the loop's clock, put in by controller()
    v_cmd = basis_robust.control_sf(CFG, p, st.ctrl, meas._replace(t=t), model)[0]
    phi = disturbance_sf(s.dist_amp, s.dist_onset, t + 0.5 * CFG.dt, len(st.q))
    inputs = dict(
        kinematics=dict(q=st.q, qd=st.qd),
        dynamics=dict(rots=kin["rots"], origins=kin["origins"], qd=st.qd, ia=st.ia),
        basis=dict(s=jnp.sin(g.omega * t)),
        controller=dict(coeffs=st.ctrl, meas=meas, model=model),
        motor=dict(v_cmd=v_cmd, ia=st.ia, qd=st.qd, phi=phi),
        rhs=dict(x=Continuous(st.q, st.qd, st.ia, st.ctrl, st.cf), ia_dot_meas=st.ia_dot_meas,
                 phi=phi),
        step=dict(state=st))
    return prep, inputs


# --------------------------------------------------------------------------- harness

def flatten(tree):
    """(array leaves, rebuild): Python numbers (the folded zeros and ones of the scalar
    form), strings and bools stay static, so the library folds them as in the rollout."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    dyn = [i for i, v in enumerate(leaves) if isinstance(v, jax.Array)]
    static = [None if i in dyn else v for i, v in enumerate(leaves)]

    def rebuild(arrays):
        out = list(static)
        for i, a in zip(dyn, arrays):
            out[i] = a
        return jax.tree_util.tree_unflatten(treedef, out)
    return [leaves[i] for i in dyn], rebuild


def array_leaves(tree):
    return [v for v in jax.tree_util.tree_leaves(tree) if isinstance(v, jax.Array)]


def total(tree):
    """Sum of a scenario's outputs: one scalar that depends on all of them."""
    leaves = [jnp.asarray(v, DTYPE) for v in array_leaves(tree)]
    return sum(leaves[1:], leaves[0])


def programs(fn, rebuild_prep, rebuild_x, K):
    """(one vmapped call, K-iteration loop, the same loop without fn).

    The loop is vmapped from outside, with prepare per scenario before it, as the rollout
    is: what does not depend on the scenario (the nominal tables, most inertials) stays
    unbatched, a scalar broadcast instead of a B-vector read (measured: the step 1.6x
    slower with every prep leaf batched). The single call, for flops only, takes the
    prepared values as (batched) arguments so that prepare's own work is not counted.
    """
    def one(tpl, g, s, prep, x, t):
        return array_leaves(fn(tpl._replace(gains=g, scenario=s), rebuild_prep(prep),
                               rebuild_x(x), t))

    single = jax.vmap(one, in_axes=(None, 0, 0, 0, 0, None))

    def looped(empty):
        def run(tpl, g, s, x0, t0):
            def scenario(g, s, x0):
                p = tpl._replace(gains=g, scenario=s)
                prep = prepare(p)

                def body(_, carry):
                    t, x = carry
                    out = x if empty else array_leaves(fn(p, prep, rebuild_x(x), t))
                    fb = EPS * total(out)                  # depends on every output
                    return t + DT_LOOP, [a + fb.astype(a.dtype) for a in x0]
                return jax.lax.fori_loop(0, K, body, (t0, x0))[1]
            return jax.vmap(scenario)(g, s, x0)
        return run
    return jax.jit(single), jax.jit(looped(False)), jax.jit(looped(True))


def compile_(fn, *args):
    t0 = time.perf_counter()
    c = fn.lower(*args).compile()
    return c, time.perf_counter() - t0


def best_time(compiled, args, repeat):
    """Best CPU seconds (process_time) and wall seconds of `repeat` runs."""
    cpu, wall = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(compiled(*args))
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def costs(compiled, batch):
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    return (float(ca.get("flops", 0.0)) / batch, float(ca.get("transcendentals", 0.0)) / batch)


def machine_peak():
    """Nominal single-core f32 peak from /proc/cpuinfo and its assumptions."""
    try:
        info = open("/proc/cpuinfo").read()
    except OSError:
        return None
    grab = lambda key: (re.search(rf"^{key}\s*:\s*(.*)$", info, re.M) or [None, ""])[1]
    flags = set(grab("flags").split())
    model = grab("model name")
    m = re.search(r"@\s*([\d.]+)\s*GHz", model)
    ghz, clock_from = (float(m.group(1)), "model name") if m else (
        float(grab("cpu MHz") or "nan") / 1000.0, "cpu MHz (nominal/TSC in a VM)")
    lanes = 16 if "avx512f" in flags else 8 if "avx" in flags else 4
    fma = "fma" in flags or "avx512f" in flags
    per_cycle = lanes * 2 * (2 if fma else 1)      # 2 vector FP units assumed
    return dict(model=model, ghz=ghz, clock_from=clock_from, lanes_f32=lanes, fma=fma,
                fp_units_assumed=2, flops_per_cycle=per_cycle, peak_gflops=per_cycle * ghz,
                # XLA:CPU compiles with LLVM "prefer-vector-width"="256" (seen in its IR
                # dump; flag xla_cpu_prefer_vector_width): the peak its code can reach.
                peak_gflops_256bit=min(lanes, 8) * 2 * (2 if fma else 1) * ghz,
                assumptions="lanes x 2 FP units x 2 (FMA) x nominal clock; one core; "
                            "no turbo; transcendentals not in the flop count")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.profile_step",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=None, help="B (default 1024; 256 --quick)")
    ap.add_argument("--iters", type=int, default=None, help="K (default 2000; 400 --quick)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed runs per measurement; the best is kept (default 3)")
    ap.add_argument("--quick", action="store_true",
                    help="B = 256 and K = 400 unless given")
    add_script_options(ap, "profile_step", "profile_step.json")
    a = ap.parse_args(argv)
    a.out = script_output(a, "profile_step", "profile_step.json")
    from jaxvcs.jobs.xla_flags import use_multi_output_fusion
    use_multi_output_fusion()  # before JAX starts its backend: the setting the commands use
    B = a.batch or (256 if a.quick else 1024)
    K = a.iters or (400 if a.quick else 2000)
    start = time.perf_counter()
    jax.config.update("jax_enable_x64", True)   # as the library is used; the profile is f32

    tpl = jaxvcs.paper_params(CFG, dtype=DTYPE)
    sc = tree_astype(sample_scenarios("robustness", B, seed=0), DTYPE)
    gains = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(v, (B,)), tpl.gains)
    t0 = jnp.asarray(T0, DTYPE)
    compile_s = {}

    # Inputs of every piece, computed once (concrete (B,) arrays + the static structure).
    box = {}

    def setup_arrays(tpl, g, s, t):
        leaves, box["rebuild"] = flatten(setup(tpl, g, s, t))
        return leaves
    leaves = jax.jit(jax.vmap(setup_arrays, in_axes=(None, 0, 0, None)))(tpl, gains, sc, t0)
    prep, inputs = box["rebuild"](leaves)
    prep_arr, rebuild_prep = flatten(prep)

    rows = {}
    pieces = dict(rhs=rhs, kinematics=kinematics, dynamics=dynamics, basis=basis,
                  controller=controller, motor=motor, step=step)
    for name, fn in pieces.items():
        x_arr, rebuild_x = flatten(inputs[name])
        single, loop, empty = programs(fn, rebuild_prep, rebuild_x, K)
        args = (tpl, gains, sc, x_arr, t0)
        c1, s1 = compile_(single, tpl, gains, sc, prep_arr, x_arr, t0)
        flops, transc = costs(c1, B)
        row = dict(flops=flops, transcendentals=transc)
        if name == "step" and "while" in c1.as_text():
            # XLA's cost analysis counts a while body once: the RK4 stage loop holds the rhs
            # once, so add the other 3 stages' rhs (their axpy glue left out).
            row.update(flops=flops + 3 * rows["rhs"]["flops"],
                       transcendentals=transc + 3 * rows["rhs"]["transcendentals"],
                       flops_note="stage loop counted once by XLA; + 3 x rhs added")
        if name != "step":   # the step is timed as a whole rollout below
            cl, sl = compile_(loop, *args)
            ce, se = compile_(empty, *args)
            (tl, wl), (te, we) = best_time(cl, args, a.repeat), best_time(ce, args, a.repeat)
            row.update(ns=(tl - te) / (K * B) * 1e9, wall_ns=(wl - we) / (K * B) * 1e9,
                       empty_loop_ns=te / (K * B) * 1e9)
            s1 += sl + se
        compile_s[name] = s1
        rows[name] = row
        print(f"  {name}: compiled in {s1:.1f} s", flush=True)

    # (a) the whole step: the library's rollout, vmapped as in the Monte-Carlo kernel.
    roll = jax.jit(jax.vmap(lambda t, g, s: rollout(t._replace(gains=g, scenario=s), CFG),
                            in_axes=(None, 0, 0)))
    cr, compile_s["rollout"] = compile_(roll, tpl, gains, sc)
    tr, wr = best_time(cr, (tpl, gains, sc), a.repeat)
    n = B * CFG.n_steps
    rows["step"].update(ns=tr / n * 1e9, wall_ns=wr / n * 1e9)

    # The controller's time includes the basis it calls: the piece is the difference.
    ctl = rows["controller"]
    rows["controller"] = dict(ns=ctl["ns"] - rows["basis"]["ns"],
                              flops=ctl["flops"] - rows["basis"]["flops"],
                              transcendentals=ctl["transcendentals"]
                              - rows["basis"]["transcendentals"],
                              control_sf_incl_basis=ctl)
    parts = ["kinematics", "dynamics", "basis", "controller", "motor"]
    rows["sum_of_pieces"] = {k: sum(rows[p][k] for p in parts)
                             for k in ("ns", "flops", "transcendentals")}
    rows["glue"] = {k: rows["rhs"][k] - rows["sum_of_pieces"][k]
                    for k in ("ns", "flops", "transcendentals")}

    peak = machine_peak()
    for r in rows.values():
        if r["ns"] > 0 and r["flops"] > 0:
            r["gflops"] = r["flops"] / r["ns"]
            if peak:
                r["fraction_of_peak"] = r["gflops"] / peak["peak_gflops"]
                r["fraction_of_peak_256bit"] = r["gflops"] / peak["peak_gflops_256bit"]

    labels = dict(step="(a) RK4 step (6 s rollout)", rhs="(b) rhs rhs_scalar",
                  kinematics="  (c) kinematics + Jacobians", dynamics="  (d) D, Cqd+G, solve",
                  basis="  (e) basis (11 Legendre)", controller="  (f) control law + dP/dt",
                  motor="  (g) motor electrical", sum_of_pieces="  sum (c)-(g)",
                  glue="  glue = rhs - sum")
    rhs_ns = rows["rhs"]["ns"]
    print(f"\nB = {B}, K = {K}, float32, best of {a.repeat} (process_time); ns per scenario "
          f"evaluation (step: per scenario-step)")
    print(f"{'':30s}{'ns':>9s}{'% rhs':>8s}{'flops':>9s}{'transc':>8s}{'GFLOP/s':>9s}"
          f"{'% peak':>8s}{'% 256b':>8s}")
    for k in ["step", "rhs", *parts, "sum_of_pieces", "glue"]:
        r = rows[k]
        gf = r.get("gflops")
        print(f"{labels[k]:30s}{r['ns']:9.1f}{100 * r['ns'] / rhs_ns:8.1f}{r['flops']:9.0f}"
              f"{r['transcendentals']:8.1f}" + (f"{gf:9.2f}" if gf else f"{'-':>9s}")
              + "".join(f"{100 * r[f]:8.2f}" if f in r else f"{'-':>8s}"
                        for f in ("fraction_of_peak", "fraction_of_peak_256bit")))
    print(f"step / rhs = {rows['step']['ns'] / rhs_ns:.2f} (RK4: 4 rhs + stage and step glue); "
          f"empty loop {rows['rhs']['empty_loop_ns']:.1f} ns/eval subtracted")
    if peak:
        print(f"peak: {peak['model']}, {peak['ghz']:.2f} GHz ({peak['clock_from']}), "
              f"{peak['lanes_f32']} f32 lanes x 2 units x {2 if peak['fma'] else 1} = "
              f"{peak['flops_per_cycle']} flop/cycle -> {peak['peak_gflops']:.0f} GFLOP/s "
              f"per core ({peak['peak_gflops_256bit']:.0f} at 256-bit vectors); "
              f"{peak['assumptions']}")
    seconds = time.perf_counter() - start
    print(f"total {seconds:.0f} s (compile {sum(compile_s.values()):.0f} s)")
    atomic_write_json(a.out, dict(
        provenance=provenance(command=" ".join(["python -m experiments.profile_step",
                                                *(sys.argv[1:] if argv is None else argv)]),
                              seconds=seconds),
        batch=B, iters=K, repeat=a.repeat, dtype="float32", config=str(CFG),
        n_steps=CFG.n_steps, units="ns per scenario evaluation (step: per scenario-step), "
        "process_time; flops per scenario evaluation (XLA cost_analysis)",
        rows=rows, peak=peak, compile_s=compile_s))


if __name__ == "__main__":
    main()

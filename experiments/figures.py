"""The paper's twelve figures from our trajectories (same content as its Figs. 1-12)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxvcs.io import atomic_save_figure  # noqa: E402


def _save(fig, out_dir, number):
    path = os.path.join(out_dir, f"fig{number:02d}.png")
    fig.tight_layout()
    atomic_save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def fig_kp(out_dir, gains):
    t = np.linspace(0, 6, 601)
    k = np.asarray(gains.kp.evaluate(jnp.asarray(t)))
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(t, k)
    ax.set(xlabel="Time (s)", ylabel="Kp (1/s)", title="The proportional gain Kp(t) (46)")
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, 1)


def fig_voltages(out_dir, number, tr, title):
    t = np.asarray(tr.t)
    v, v_cmd = np.asarray(tr.v), np.asarray(tr.v_cmd)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for i in range(v.shape[1]):
        line, = ax.plot(t, v[:, i], label=f"V{i + 1}")
        if np.any(np.abs(v_cmd[:, i]) > np.abs(v[:, i]) + 1e-9):
            ax.plot(t, np.clip(v_cmd[:, i], -60, 60), ":", color=line.get_color(),
                    label=f"V{i + 1} commanded (clipped to ±60 in the plot)")
    ax.axhline(40, color="k", lw=0.6, ls="--")
    ax.axhline(-40, color="k", lw=0.6, ls="--")
    ax.set(xlabel="Time (s)", ylabel="Voltage (V)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, number)


def fig_xy(out_dir, number, tr, title):
    x, xd = np.asarray(tr.x), np.asarray(tr.xd)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(xd[:, 0], xd[:, 1], "--", label="Desired trajectory")
    ax.plot(x[:, 0], x[:, 1], label="Robot path")
    ax.set(xlabel="X (m)", ylabel="Y (m)", title=title, xlim=(0.6, 0.9), ylim=(0.6, 0.95))
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, number)


def fig_errors(out_dir, number, tr, title):
    t = np.asarray(tr.t)
    err = np.asarray(tr.xd) - np.asarray(tr.x)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for i, name in enumerate("XYZ"):
        ax.plot(t, err[:, i], label=f"{name} position error")
    ax.set(xlabel="Time (s)", ylabel="Tracking error (m)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, number)


def fig_coeffs(out_dir, number, tr, title):
    t = np.asarray(tr.t)
    p = np.asarray(tr.ctrl)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(t, p)
    ax.set(xlabel="Time (s)", ylabel="Legendre coefficients P (V)", title=title)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, number)


def all_figures(out_dir, trajectories, gains):
    """trajectories: case name -> Outputs. Returns the list of written paths."""
    tr = trajectories
    paths = [fig_kp(out_dir, gains)]
    c = tr["sim1_conventional"]
    paths += [fig_voltages(out_dir, 2, c, "Control efforts in Simulation 1"),
              fig_xy(out_dir, 3, c, "Tracking in the xy plane, Simulation 1"),
              fig_errors(out_dir, 4, c, "Task-space tracking errors, Simulation 1")]
    s = tr["sim2_legendre"]
    paths += [fig_xy(out_dir, 5, s, "Tracking in the xy plane, Simulation 2"),
              fig_errors(out_dir, 6, s, "Task-space tracking errors, Simulation 2"),
              fig_voltages(out_dir, 7, s, "Control efforts in Simulation 2"),
              fig_coeffs(out_dir, 8, s, "Legendre coefficients, Simulation 2")]
    u = tr["sim2_increased_uncertainty"]
    paths += [fig_xy(out_dir, 9, u, "xy tracking, increased uncertainty (Jhat=0.5J, Krhat=0.25Kr)"),
              fig_voltages(out_dir, 10, u, "Motor voltages, increased uncertainty")]
    if "sim3_adaptive_jacobian" in tr:
        a = tr["sim3_adaptive_jacobian"]
        paths += [fig_xy(out_dir, 11, a, "xy tracking, adaptive Jacobian controller (Sim. 3)"),
                  fig_voltages(out_dir, 12, a, "Control efforts, adaptive Jacobian (Sim. 3)")]
    return paths

"""Figures: the paper's Figures 1, 3 and 4, and PRONTO's convergence. matplotlib is imported lazily."""

import numpy as np

COLORS = {"standard": "tab:blue", "sensitivity": "tab:orange", "closed-loop": "tab:green", "ensemble": "tab:purple"}
LABELS = {
    "standard": "standard optimum",
    "sensitivity": "sensitivity optimum",
    "closed-loop": "closed-loop sensitivity optimum",
    "ensemble": "ensemble optimum",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure1(path, desired_xy, nominal_xy: dict, perturbed_xy: dict, ratios):
    """Both optima, the desired path and the feedforward-only runs at each friction ratio."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharex=True, sharey=True)
    cmap = plt.get_cmap("viridis")
    for ax, method in zip(axes, ("standard", "sensitivity")):
        ax.plot(*desired_xy.T, "k--", lw=1, label="desired path")
        for i, r in enumerate(ratios):
            xy = perturbed_xy[method][i]
            ax.plot(*xy.T, color=cmap(i / max(len(ratios) - 1, 1)), lw=1, label=f"no feedback, r = {r:.2f}")
        ax.plot(*nominal_xy[method].T, color="tab:red", lw=2.5, label="nominal optimum (r = 1)")
        ax.set_title(LABELS[method].capitalize())
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    axes[1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.suptitle("Figure 1: feedforward-only runs with friction mu = r mu0")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _error_panel(ax, ratios, case, title):
    """E(r) of both methods; r = 1 (the nominal itself, E = 0) is left out of the log axis."""
    ratios = np.asarray(ratios)
    nominal = np.abs(ratios - 1.0) < 1e-9
    top = max(np.nanmax(np.r_[case[m]["E_position"], 1e-3]) for m in case) * 1.6
    for method, data in case.items():
        E = np.where(nominal, np.nan, np.asarray(data["E_position"], float))
        ax.plot(ratios, E, "o-", ms=3, color=COLORS[method], label=LABELS[method])
        bad = np.asarray(data["diverged"], bool)
        if bad.any():
            ax.plot(
                ratios[bad],
                np.full(bad.sum(), top),
                "x",
                color=COLORS[method],
                ms=7,
                label=f"{LABELS[method]}: diverged ({bad.sum()})",
            )
    ax.axvline(1.0, color="gray", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("friction ratio r = mu / mu0")
    ax.grid(alpha=0.3, which="both")


def figure3(path, ratios, sweeps: dict):
    """Position L2 error vs friction: no / medium / high-gain feedback, both gain protocols."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    names = {"none": "no feedback", "medium": "medium gain (Q, 50 R)", "high": "high gain (Q, R)"}
    protocol_names = {
        "shared": "gains around the standard optimum (paper)",
        "own": "gains around each trajectory (footnote 4)",
    }
    for row, protocol in enumerate(("shared", "own")):
        for col, fb in enumerate(("none", "medium", "high")):
            ax = axes[row, col]
            _error_panel(ax, ratios, sweeps[protocol][fb], f"{names[fb]}\n{protocol_names[protocol]}")
            if col == 0:
                ax.set_ylabel("position error E(r) [m s^1/2]")
    for ax in axes.ravel():
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("Figure 3: L2 position error from the nominal optimum vs friction")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure4(path, ratios, sweeps: dict):
    """Position L2 error vs friction under partial-state feedback (no theta, theta')."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    for ax, protocol, title in zip(
        axes, ("shared", "own"), ("gains around the standard optimum", "gains around each trajectory")
    ):
        _error_panel(ax, ratios, sweeps[protocol]["partial"], f"medium gain, no theta / theta' feedback\n{title}")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("position error E(r) [m s^1/2]")
    fig.suptitle("Figure 4: partial-state feedback")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure5(path, ratios, cases: dict, timing: str):
    """Position L2 error vs friction of the four optima (`cases[level][method]`, as Figure 3's
    cases) under each tracking gain; `timing` (the solve times) under the title."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(cases), figsize=(6.5 * len(cases), 4.8), squeeze=False)
    names = {"medium": "medium gain (Q, 50 R)", "high": "high gain (Q, R)"}
    for ax, (level, case) in zip(axes[0], cases.items()):
        _error_panel(ax, ratios, case, f"{names.get(level, level)}, gains around the standard optimum")
        ax.set_ylabel("position error E(r) [m s^1/2]")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Figure 5: robust optima under the tracking loop\n{timing}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def convergence(path, solutions: dict):
    """-Dh.zeta and the cost per iteration, for each named `Solution`."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, sol in solutions.items():
        n = int(sol.stats.iterations)
        axes[0].semilogy(-np.asarray(sol.stats.dh_zeta[: n + 1]), ".-", label=name)
        c = np.asarray(sol.stats.cost[: n + 1])
        axes[1].semilogy(c - float(sol.cost) + 1e-12, ".-", label=name)
    axes[0].set(xlabel="iteration", ylabel="-Dh(xi).zeta", title="descent decrement")
    axes[1].set(xlabel="iteration", ylabel="h(xi_i) - h(xi_final)", title="cost gap")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def bounded_controls(path, ts, controls: dict, u_max, labels):
    """Each control against its bounds +-`u_max`: for each named method (rows), the
    unconstrained and the bounded optimum's `us` (a pair in `controls`), one column per control."""
    plt = _plt()
    rows, columns = len(controls), len(u_max)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 2.8 * rows), sharex=True, squeeze=False)
    for r, (method, (free, bounded)) in enumerate(controls.items()):
        for j in range(columns):
            ax = axes[r, j]
            ax.plot(ts, free[:, j], color="0.6", lw=1, label="unconstrained")
            ax.plot(ts, bounded[:, j], color="C0", lw=1.2, label="bounded")
            for sign in (-1, 1):
                ax.axhline(sign * u_max[j], color="C3", ls="--", lw=0.8)
            ax.set_ylim(-2.2 * u_max[j], 2.2 * u_max[j])
            ax.set_title(f"{method}: {labels[j]}", fontsize=9)
            ax.grid(alpha=0.3)
            if r == rows - 1:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def descent(path, profile, beta: float = 0.7):
    """The true projected cost along a descent direction against the model and the Armijo line.

    `profile` is a `jaxsens.DescentProfile`; the Armijo trial points gamma = beta^j (`beta`: the
    search's, `Armijo().beta` by default) are marked where they fall inside its range, their
    costs interpolated on its grid, green where sufficient decrease holds (the search takes the
    first of those, the largest).
    """
    plt = _plt()
    g = np.asarray(profile.gammas)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(g, profile.cost, "k-", label="h(P(xi + gamma zeta)) (true)")
    ax.plot(g, profile.model, "--", label="LQ model prediction")
    ax.plot(g, profile.armijo, ":", label="Armijo line")
    trials = beta ** np.arange(40)
    trials = trials[(trials >= g.min()) & (trials <= g.max())]
    true = np.interp(trials, g, profile.cost)
    ok = true <= np.interp(trials, g, profile.armijo)
    ax.plot(trials[ok], true[ok], "go", label="Armijo trials: sufficient decrease")
    ax.plot(trials[~ok], true[~ok], "rx", label="Armijo trials: insufficient")
    ax.set(
        xlabel="step gamma",
        ylabel="cost h",
        title=f"descent diagnostic (Dh.zeta = {float(profile.dh_zeta):.3g}, tau = {float(profile.curvature):.2f})",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

"""Markdown report of the mismatch workflow with PNG plots (matplotlib, the optional ``report`` extra).

``write_report(result, path, eps_before=..., eps_after=..., t_s=...)`` writes
``path`` and, beside it, ``<stem>_eps.png`` (held-out prediction error before and
after the correction) and ``<stem>_theta.png`` (``θ̂`` of every flagged pair with
its band).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cpa_stream.errors import InvalidParameterError

__all__ = ["write_report", "report_markdown"]


def _matplotlib():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the install
        raise InvalidParameterError("--report needs matplotlib: pip install 'cpa-stream[report]'") from None
    return plt


def _plot_eps(path: Path, result, eps_before, eps_after, t_s) -> None:
    plt = _matplotlib()
    outs = result.original_model.outputs
    fig, axes = plt.subplots(len(outs), 1, figsize=(9, 2.6 * len(outs)), squeeze=False, sharex=True)
    for ax, o, b, a in zip(axes[:, 0], outs, eps_before, eps_after):
        ax.plot(t_s, b, lw=0.6, color="tab:red", label=f"before (var {np.var(b):.4g})")
        ax.plot(t_s, a, lw=0.6, color="tab:green", label=f"after (var {np.var(a):.4g})")
        ax.set_ylabel(f"eps {o}")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("plant time [s] (held-out data)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_theta(path: Path, result) -> None:
    plt = _matplotlib()
    pm, first = result.original_model, result.iterations[0].find
    pairs = sorted(p for p, e in first.evidence.items() if e.theta_significant or p in first.mismatched) or sorted(first.evidence)
    fig, axes = plt.subplots(len(pairs), 1, figsize=(9, 2.4 * len(pairs)), squeeze=False)
    th = first.theta
    for ax, (i, j) in zip(axes[:, 0], pairs):
        k = np.arange(th.theta.shape[-1])
        ax.fill_between(k, th.theta_lo[i, j], th.theta_hi[i, j], color="tab:blue", alpha=0.25, label="95% band")
        ax.plot(k, th.theta[i, j], color="tab:blue", label=f"θ̂ {pm.label(i, j)}")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("lag [samples]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def report_markdown(result, eps_png: str | None, theta_png: str | None) -> str:
    pm = result.original_model
    lines = ["# Model-plant mismatch report", "", f"Model: {len(pm.outputs)} output(s) {list(pm.outputs)}, "
             f"{len(pm.inputs)} input(s) {list(pm.inputs)}, Ts = {pm.ts_s:g} s. Stopped: **{result.stopped}** "
             f"after {len(result.iterations)} round(s).", "", "## Findings", "",
             "| pair | status | effect | estimate | interval | direction | p (Holm) |", "|---|---|---|---|---|---|---|"]
    for f in result.findings:
        rows = f.effects or (None,)
        for e in rows:
            est = "—" if e is None else f"{e.estimate:.4g}"
            ci = "—" if e is None else f"[{e.ci[0]:.4g}, {e.ci[1]:.4g}]"
            lines.append(f"| {pm.label(f.i, f.j)} | {f.status} | {'none' if e is None else e.effect} | {est} | {ci} | "
                         f"{'—' if e is None else e.direction} | {f.evidence.p_adjusted:.3g} |")
    notes = [f.note for f in result.findings if f.note]
    lines += [""] + [f"* {n}" for n in notes] + ([""] if notes else [])
    if result.refused:
        lines += ["## Corrections refused", ""] + [f"* {r}" for r in result.refused] + [""]
    lines += ["## Rounds", ""]
    for it in result.iterations:
        texts = [e.text for f in it.findings for e in f.effects] or ["nothing significant"]
        lines.append(f"{it.index}. " + "; ".join(texts))
    if result.gap is not None:
        g = result.gap
        lines += ["", f"## Held-out check ({g.n_samples} samples, {g.start_s:g}–{g.end_s:g} s)", "",
                  "| output | eps var before | after | reduction | max Q before | max Q after |", "|---|---|---|---|---|---|"]
        for i, o in enumerate(pm.outputs):
            lines.append(f"| {o} | {g.before.eps_var[i]:.4g} | {g.after.eps_var[i]:.4g} | {g.variance_reduction[i]:.1%} | "
                         f"{np.nanmax(g.before.q[i]):.1f} | {np.nanmax(g.after.q[i]):.1f} |")
        lines += ["", "Dither-correlation test after correction: " + ("no pair rejects." if g.closed else
                  "still rejects for " + ", ".join(f"{pm.outputs[i]}/{result.dithers[k]}" for i, k in sorted(g.after.flagged)) + ".")]
    for title, png in (("Prediction error before/after (held out)", eps_png), ("θ̂ with bands", theta_png)):
        if png:
            lines += ["", f"## {title}", "", f"![{title}]({png})"]
    return "\n".join(lines) + "\n"


def write_report(result, path: str | Path, *, eps_before=None, eps_after=None, t_s=None) -> list[str]:
    """Write the markdown report and its PNGs; returns the paths written."""
    path = Path(path)
    eps_png = theta_png = None
    written = []
    if eps_before is not None and result.gap is not None:
        eps_png = f"{path.stem}_eps.png"
        _plot_eps(path.parent / eps_png, result, eps_before, eps_after, t_s)
        written.append(str(path.parent / eps_png))
    theta_png = f"{path.stem}_theta.png"
    _plot_theta(path.parent / theta_png, result)
    written.append(str(path.parent / theta_png))
    path.write_text(report_markdown(result, eps_png, theta_png), encoding="utf-8")
    return [str(path)] + written

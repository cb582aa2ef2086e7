"""Rerun output of the mismatch workflow (``mismatch/...``, docs/formats.md#rerun-recording) on a :class:`~recorders.rerun_sink.RerunSink`.

A Rerun view always draws on the one timeline the time panel has selected, so all
that is not a signal over plant time is written timeline-free (static bars and
Markdown), and every tab of a mismatch recording draws on ``plant_time``:

* ``mismatch/<output>__<input>/bars/…``: θ̂ of the first round by lag as bars
  (``theta_significant`` red where the band excludes 0, ``theta`` blue elsewhere)
  over the band's grey bars (``band_high``, ``band_low``); ``mismatch/<output>__<input>/rounds/round_<k>``:
  every round's θ̂ side by side;
* ``mismatch/<output>__<input>/theta`` (+ ``/ci_low``, ``/ci_high``): the same first-round θ̂ by
  lag on the ``lag`` timeline (later rounds under ``…/round_<k>/theta``), for reading back;
* ``mismatch/gap/<output>/eps_before`` and ``/eps_after``: held-out prediction errors (``plant_time``);
* ``mismatch/gap/<output>/var_before`` / ``var_after`` and ``mismatch/gap/<output>/q_before`` / ``q_after``;
* ``mismatch/iterations/<output>``: estimation-segment ε variance per round, as bars by round;
* ``mismatch/findings``: the findings, rounds and held-out check as Markdown tables;
  ``mismatch/result``: the whole mismatch document (docs/formats.md#mismatch-document), for programs;
* ``events``: one line per named effect, ambiguity and the stop reason, at the held-out data's start.
"""
from __future__ import annotations

import json

import numpy as np
import rerun as rr

from recorders.blueprints import CYCLE, PALETTE, bars
from recorders.report import report_markdown
from recorders.rerun_sink import BAND_COLOR, INDEX_COLOR, RerunSink
from recorders.timelines import time_columns

__all__ = ["MismatchSink"]

BEFORE_COLOR, AFTER_COLOR = (214, 39, 40), (44, 160, 44)


class MismatchSink(RerunSink):
    """A :class:`RerunSink` that also writes workflow results."""

    def log_theta(self, output: str, inp: str, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, sub: str = "") -> None:
        base = f"mismatch/{output}__{inp}{'/' + sub if sub else ''}/theta"
        self._style(base, f"θ̂ {output}←{inp}", INDEX_COLOR)
        self._style(f"{base}/ci_low", "band low", BAND_COLOR, 1.0)
        self._style(f"{base}/ci_high", "band high", BAND_COLOR, 1.0)
        idx = [rr.TimeColumn("lag", sequence=np.arange(theta.size))]
        for path, vals in ((base, theta), (f"{base}/ci_low", lo), (f"{base}/ci_high", hi)):
            self.rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(vals, float)))
        if not sub:
            self.log_theta_bars(output, inp, theta, lo, hi)

    def log_theta_bars(self, output: str, inp: str, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """θ̂ by lag as bars (static): red where the band [lo, hi] excludes 0, blue elsewhere, over the grey band."""
        theta, lo, hi = (np.nan_to_num(np.asarray(x, float)) for x in (theta, lo, hi))
        lags = np.arange(theta.size, dtype=float)
        sig = (lo > 0) | (hi < 0)
        base = f"mismatch/{output}__{inp}/bars"
        for name, vals, color, width in (("band_high", hi, PALETTE["xcorr_band"], 0.9),
                                         ("band_low", lo, PALETTE["xcorr_band"], 0.9),
                                         ("theta", np.where(sig, 0.0, theta), PALETTE["index"], 0.45),
                                         ("theta_significant", np.where(sig, theta, 0.0), PALETTE["alarm"], 0.45)):
            self.rec.log(f"{base}/{name}", bars(vals, lags, color, width), static=True)

    def log_rounds(self, output: str, inp: str, thetas: dict[int, np.ndarray]) -> None:
        """Every round's θ̂ of one pair as bars side by side at each lag (static)."""
        n = max(len(thetas), 1)
        width = 0.8 / n
        for k, (rnd, th) in enumerate(sorted(thetas.items())):
            centres = np.arange(np.asarray(th).size, dtype=float) - 0.4 + width * (k + 0.5)
            self.rec.log(f"mismatch/{output}__{inp}/rounds/round_{rnd}",
                         bars(np.nan_to_num(np.asarray(th, float)), centres, CYCLE[k % len(CYCLE)], width), static=True)

    def log_gap_signals(self, output: str, t_s: np.ndarray, before: np.ndarray, after: np.ndarray) -> None:
        for name, vals, color in (("eps_before", before, BEFORE_COLOR), ("eps_after", after, AFTER_COLOR)):
            path = f"mismatch/gap/{output}/{name}"
            self._style(path, f"{output} {name}", color, 1.0)
            self.rec.send_columns(path, indexes=time_columns(plant_time_s=np.asarray(t_s, float)),
                                  columns=rr.Scalars.columns(scalars=np.asarray(vals, float)))

    def _log_round_variances(self, result) -> None:
        outs = result.original_model.outputs
        rounds = np.array([float(it.index) for it in result.iterations])
        for i, o in enumerate(outs):
            var = np.array([float(it.eps_var[i]) for it in result.iterations])
            if var.size:
                self.rec.log(f"mismatch/iterations/{o}", bars(var, rounds, CYCLE[i % len(CYCLE)], 0.6), static=True)

    def log_workflow(self, result, *, eps_before=None, eps_after=None, t_s=None) -> None:
        """Everything of a :class:`~cpa_stream.mismatch.workflow.results.WorkflowResult`."""
        pm = result.original_model
        if t_s is not None and len(t_s):
            self.plant_now_s = float(np.asarray(t_s, float)[0])   # events at the held-out data's start
        rounds: dict[tuple[int, int], dict[int, np.ndarray]] = {}
        for it in result.iterations:
            th = it.find.theta
            for (i, j) in sorted(it.find.evidence):
                self.log_theta(pm.outputs[i], pm.inputs[j], th.theta[i, j], th.theta_lo[i, j], th.theta_hi[i, j],
                               sub="" if it.index == 1 else f"round_{it.index}")
                rounds.setdefault((i, j), {})[it.index] = th.theta[i, j]
            self.rec.set_time("iteration", sequence=it.index)
            for i, o in enumerate(pm.outputs):
                self.rec.log(f"mismatch/iterations/{o}/eps_var", rr.Scalars([float(it.eps_var[i])]))
            for f in it.findings:
                for e in f.effects:
                    self.log_event(f"round {it.index}: {e.text}", level="warning")
                if f.status == "ambiguous":
                    self.log_event(f"round {it.index}: {f.note}", level="warning")
        self.rec.reset_time()
        for (i, j), by_round in rounds.items():
            self.log_rounds(pm.outputs[i], pm.inputs[j], by_round)
        self._log_round_variances(result)
        if result.gap is not None:
            g = result.gap
            for i, o in enumerate(pm.outputs):
                for key, val in (("var_before", g.before.eps_var[i]), ("var_after", g.after.eps_var[i]),
                                 ("q_before", np.nanmax(g.before.q[i])), ("q_after", np.nanmax(g.after.q[i]))):
                    self.rec.log(f"mismatch/gap/{o}/{key}", rr.Scalars([float(val)]), static=True)
            if eps_before is not None:
                for i, o in enumerate(pm.outputs):
                    self.log_gap_signals(o, t_s, eps_before[i], eps_after[i])
        self.log_event(f"workflow stopped: {result.stopped}")
        self.rec.log("mismatch/findings", rr.TextDocument(report_markdown(result, None, None),
                                                          media_type="text/markdown"), static=True)
        self.rec.log("mismatch/result", rr.TextDocument(json.dumps(result.to_json(), allow_nan=False, ensure_ascii=False),
                                                        media_type="application/json"), static=True)

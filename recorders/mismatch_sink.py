"""Rerun output of the mismatch workflow (``mismatch/...``, docs/formats.md#rerun-recording) on a :class:`~recorders.rerun_sink.RerunSink`.

Entities (timeline ``lag`` for impulse responses, ``plant_time`` for signals,
``iteration`` for the per-round statistics):

* ``mismatch/<output>__<input>/theta`` (+ ``/ci_low``, ``/ci_high``): ``θ̂`` of the
  first round by lag, with its percentile band; later rounds under
  ``mismatch/<output>__<input>/round_<k>/theta``;
* ``mismatch/gap/<output>/eps_before`` and ``/eps_after``: held-out prediction errors;
* ``mismatch/gap/<output>/var_before`` / ``var_after`` and ``mismatch/gap/<output>/q_before`` / ``q_after``;
* ``mismatch/iterations/<output>/eps_var``: estimation-segment variance per round;
* ``mismatch/result``: the whole mismatch document (docs/formats.md#mismatch-document) as text;
* ``events``: one line per named effect, ambiguity and the stop reason.
"""
from __future__ import annotations

import json

import numpy as np
import rerun as rr

from recorders.rerun_sink import BAND_COLOR, INDEX_COLOR, RerunSink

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

    def log_gap_signals(self, output: str, t_s: np.ndarray, before: np.ndarray, after: np.ndarray) -> None:
        for name, vals, color in (("eps_before", before, BEFORE_COLOR), ("eps_after", after, AFTER_COLOR)):
            path = f"mismatch/gap/{output}/{name}"
            self._style(path, f"{output} {name}", color, 1.0)
            self.rec.send_columns(path, indexes=[rr.TimeColumn("plant_time", timestamp=np.asarray(t_s, float))],
                                  columns=rr.Scalars.columns(scalars=np.asarray(vals, float)))

    def log_workflow(self, result, *, eps_before=None, eps_after=None, t_s=None) -> None:
        """Everything of a :class:`~cpa_stream.mismatch.workflow.results.WorkflowResult`."""
        pm = result.original_model
        for it in result.iterations:
            th = it.find.theta
            for (i, j) in sorted(it.find.evidence):
                self.log_theta(pm.outputs[i], pm.inputs[j], th.theta[i, j], th.theta_lo[i, j], th.theta_hi[i, j],
                               sub="" if it.index == 1 else f"round_{it.index}")
            self.rec.set_time("iteration", sequence=it.index)
            for i, o in enumerate(pm.outputs):
                self.rec.log(f"mismatch/iterations/{o}/eps_var", rr.Scalars([float(it.eps_var[i])]))
            for f in it.findings:
                for e in f.effects:
                    self.log_event(f"round {it.index}: {e.text}", level="warning")
                if f.status == "ambiguous":
                    self.log_event(f"round {it.index}: {f.note}", level="warning")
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
        self.rec.log("mismatch/result", rr.TextDocument(json.dumps(result.to_json(), allow_nan=False),
                                                        media_type="application/json"), static=True)

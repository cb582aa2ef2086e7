"""Assessing one window: the indices, the bootstrap replicates, the intervals and the typed results.

* :mod:`.indices` — ξ, η, τ_s from an AR / ARMA model (closed-loop impulse response);
* :mod:`.replicates`, :mod:`.bootstrap` — the residual bootstrap, vectorised across replicates;
* :mod:`.intervals` — one small function per interval method;
* :mod:`.analytic` — analytic comparators (delta method, profile likelihood);
* :mod:`.stationarity` — the ADF / KPSS screen of a window;
* :mod:`.assessment` — the one-window call; :mod:`.results` — its frozen results.
"""
from __future__ import annotations

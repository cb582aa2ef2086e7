"""Time-series models of a window: AR (LS / Yule-Walker / Burg), order selection, ARMA, the online AR twin.

* :mod:`.lagpoly` — lag-polynomial helpers: step-down / step-up, stability;
* :mod:`.ar_kernels` — the nested least-squares and Burg recursions every AR fit shares;
* :mod:`.ar` — :func:`~cpa_stream.models.ar.fit_ar` and the batched series blocks;
* :mod:`.ar_select` — AIC / BIC order selection over nested fits;
* :mod:`.incremental_ar` — :class:`~cpa_stream.models.incremental_ar.IncrementalAR`, the online twin of ``fit_ar``;
* :mod:`.arma`, :mod:`.arma_ml` — ARMA by conditional sum of squares and exact Gaussian likelihood;
* :mod:`.model_select` — the choice between model classes.
"""
from __future__ import annotations

"""How often ``model = "auto"`` chooses ARMA on the panel: the class choice alone, per window.

The coverage study under ``model = "auto"`` (:func:`.panel_study.panel_study` with
``PanelStudyConfig(model="auto")``) assesses every window by the route it chose;
that costs an ARMA bootstrap (≈ 0.3–0.5 s CPU) per ARMA window. The choice itself is
only :func:`cpa_stream.models.model_class.choose_model_class` (an AIC order search and
one ARMA candidate fit, ≈ 10–20 ms), so it is counted here on every loop and ``N`` of
the panel, on exactly the windows the panel study assesses
(:func:`.panel_study.study_windows`: same seeds, window ``k`` is row ``k``).

Examples
--------
>>> rows = panel_model_choices(("pi-integrated",), (200,), mc=3, seed=1)
>>> rows[0]["loop"], rows[0]["windows"], rows[0]["ar"] + rows[0]["arma"] + rows[0]["failed"]
('pi-integrated', 3, 3)
"""
from __future__ import annotations

import time

import numpy as np

from cpa_stream.errors import CpaError, InvalidParameterError
from cpa_stream.models.model_class import choose_model_class
from cpa_stream.tasks import KeyedResults, TaskMap, serial_map
from cpa_stream.validation.panel import get_loop
from cpa_stream.validation.panel_study import class_counts, study_windows

__all__ = ["panel_model_choices"]


def _choose_cell(loop: str, n: int, mc: int, seed: int, max_order: int, arma_order: tuple[int, int]) -> dict:
    """One (loop, N) cell: the class of each of its ``mc`` windows and the CPU the choice took."""
    y = study_windows(loop, n, mc, seed)
    names, ar_orders, dbic, cpu = [], [], [], []
    for row in y:
        t0 = time.process_time()
        try:
            c = choose_model_class(row, max_order=max_order, arma_order=arma_order)
        except (CpaError, ArithmeticError, np.linalg.LinAlgError):
            names.append("")
            continue
        finally:
            cpu.append(time.process_time() - t0)
        names.append(c.name)
        ar_orders.append(c.ar_order)
        dbic.append(c.bic_ar - c.bic_arma)
    d = np.asarray(dbic, dtype=float)
    d = d[np.isfinite(d)]
    return {"loop": loop, "N": int(n), **class_counts(names),
            "ar_order_median": float(np.median(ar_orders)) if ar_orders else None,
            "bic_ar_minus_arma_median": float(np.median(d)) if d.size else None,
            "choice_cpu_ms_median": 1e3 * float(np.median(cpu))}  # median: a worker's first call compiles


def panel_model_choices(loops, n_values, *, mc: int = 200, seed: int = 1, max_order: int = 20,
                        arma_order: tuple[int, int] = (5, 5), task_map: TaskMap | None = None) -> list[dict]:
    """Per (loop, N): windows choosing AR / ARMA / failing, median AR order, median ``BIC_AR − BIC_ARMA``,
    median CPU of one choice.

    One task per cell, keyed ``(loop, N)``; the rows come back in ``loops × n_values`` order.
    """
    loops, n_values = tuple(loops), tuple(int(n) for n in n_values)
    for name in loops:
        get_loop(name)
    if mc < 1 or not n_values or min(n_values) < 50:
        raise InvalidParameterError(f"mc, n_values: expected mc >= 1 and every N >= 50, got mc={mc}, "
                                    f"n_values={list(n_values)}")
    keys = [(name, n) for name in loops for n in n_values]
    filed = KeyedResults(keys)
    tasks = ((k, (k[0], k[1], int(mc), int(seed), int(max_order), tuple(arma_order))) for k in keys)
    for key, row in (task_map or serial_map)(_choose_cell, tasks):
        filed.add(key, row)
    done = filed.complete()
    return [done[k] for k in keys]

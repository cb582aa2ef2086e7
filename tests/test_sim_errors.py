"""Every error message the simulator raises, pinned (cpa_stream.sim, cpa_stream.cli.simulate)."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.controllers import DMCController, TransferController, imc_fopdt, imc_invert, pi_controller
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.loop import ClosedLoop, run_signals, simulate
from cpa_stream.sim.mismatch import Mismatch, parse_mismatch
from cpa_stream.sim.plant import DisturbanceModel, TFMatrix
from cpa_stream.sim.scenarios import get_scenario
from cpa_stream.sim.transfer import ContinuousTF, DiscreteTF, discretise, fopdt, lags, second_order

G = DiscreteTF(np.r_[0, 0.5], np.r_[1, -0.5], 1.0)
G2 = TFMatrix(((G, None), (None, G)), 1.0)
SISO = TFMatrix.siso(G, 1.0)
DIST = DisturbanceModel.diagonal([fopdt(1.0, 2.0)], 0.1, 1.0)


def _loop(**kw):
    args = dict(plant=SISO, model=SISO, controller=pi_controller(0.2, 5.0, 1.0), disturbance=DIST)
    args.update(kw)
    return ClosedLoop(**args)


def _sim_args(**kw):
    # parse through the command's own parser so every option keeps its default as the command grows
    from cpa_stream.cli.simulate import add_parser

    args = add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(
        ["harris-example", "--duration", "10", "--json", "-"])
    for key, value in kw.items():
        setattr(args, key, value)
    return args


def _cli(**kw):
    from cpa_stream.cli.simulate import run

    return run(_sim_args(**kw))


CASES = [
    # transfer.py
    (lambda: fopdt(1.0, 5.0, -1.0), r"dead_time_s must be finite and >= 0, got -1\.0"),
    (lambda: ContinuousTF((1.0,), (0.0, 1.0)), r"den: expected a polynomial with non-zero leading coefficient"),
    (lambda: ContinuousTF((1.0, 0.0, 1.0), (1.0, 1.0)), r"num: an improper transfer function \(num degree 2 > den degree 1\)"),
    (lambda: DiscreteTF(np.ones((2, 2)), np.ones(2)), r"num, den: expected 1-D coefficient arrays, got shapes \(2, 2\), \(2,\)"),
    (lambda: DiscreteTF(np.ones(2), np.r_[0.0, 1.0]), r"den\[0\]: the z⁰ coefficient must be non-zero"),
    (lambda: DiscreteTF(np.r_[np.nan], np.ones(1)), r"num, den: coefficients must be finite"),
    (lambda: G.delayed(-2), r"samples: cannot advance by 2 samples a transfer function with delay 1"),
    (lambda: second_order(1.0, 0.0, 0.5), r"tau_s, zeta: expected both > 0, got 0\.0, 0\.5"),
    (lambda: discretise(fopdt(1.0, 5.0), 0.0), r"ts_s must be a finite sample time > 0, got 0\.0"),
    # plant.py
    (lambda: TFMatrix(((G,),), 1.0, ("a", "a")), r"output_names: expected 1 distinct names, got \('a', 'a'\)"),
    (lambda: TFMatrix(((G, G), (G,)), 1.0), r"elements: expected a non-empty rectangular matrix, got row lengths \[2, 1\]"),
    (lambda: TFMatrix(((1.0,),), 1.0), r"elements\[0\]\[0\]: expected DiscreteTF or None, got float"),
    (lambda: SISO.apply(np.zeros((2, 5))), r"x: expected shape \(\.\.\., 1, N\), got \(2, 5\)"),
    (lambda: DisturbanceModel(SISO, np.eye(2)), r"covariance: expected a symmetric \(1, 1\) matrix, got shape \(2, 2\)"),
    (lambda: DisturbanceModel(SISO, [[-1.0]]), r"covariance: must be positive semi-definite"),
    # dither.py
    (lambda: DitherSpec("pink", 1.0), r"kind: expected 'white' or 'prbs', got 'pink'"),
    (lambda: DitherSpec("white", -1.0), r"variance: expected a finite value >= 0, got -1\.0"),
    (lambda: DitherSpec("prbs", 1.0, clock_samples=0), r"clock_samples: expected an integer >= 1, got 0"),
    (lambda: DitherSpec("white", 1.0, channels=(3,)).generate(np.random.default_rng(0), (2, 5)), r"channels: expected indices in 0\.\.1, got \[3\]"),
    # controllers
    (lambda: TransferController(SISO, feedback="u"), r"feedback: expected 'y' or 'eps', got 'u'"),
    (lambda: TransferController(SISO).realise(G2), r"model: controller K is 1x1, so the model must be 1x1, got \(2, 2\)"),
    (lambda: TransferController(SISO).realise(SISO, hold=(4,)), r"hold: expected input indices in 0\.\.0, got \(4,\)"),
    (lambda: pi_controller(1.0, 0.0, 1.0), r"ti_s: expected integral times > 0, got \[0\.0\]"),
    (lambda: pi_controller(1.0, 2.0, 1.0, pairing=[(0, 0), (1, 1)]), r"pairing: expected 1 \(output, input\) pairs, got 2"),
    (lambda: imc_fopdt(1.0, 5.0, 0.0, 1.0), r"lambda_s: expected an IMC filter time constant > 0, got 0\.0"),
    (lambda: imc_fopdt(0.0, 5.0, 1.0, 1.0), r"gain: expected a finite non-zero model gain, got 0\.0"),
    (lambda: imc_invert(lags(1.0, (5.0, 3.0)), 1.0, 1.0, filter_order=1), r"filter_order: Q must be proper, so it needs >= 2 \(the model's relative degree\), got 1"),
    (lambda: DMCController(5, 6), r"control_horizon, prediction_horizon: expected integers 1 <= M <= P, got M=6, P=5"),
    (lambda: DMCController(5, 2, 0.5), r"move_suppression: expected a factor >= 1, got 0\.5"),
    (lambda: DMCController(5, 2).realise(None), r"model: DMC needs the controller's process model Ĝ, got None"),
    (lambda: DMCController(5, 2).realise(TFMatrix.siso(DiscreteTF(np.r_[1.0, 0.5], np.r_[1.0, -0.5]), 1.0)),
     r"model: DMC needs a strictly proper model \(every b_ij >= 1, the ZOH sample counted\)"),
    # loop.py
    (lambda: _loop(model=G2), r"model: expected the plant's shape \(1, 1\), got \(2, 2\)"),
    (lambda: _loop(model=TFMatrix.siso(G, 2.0)), r"model: sample time 2\.0 s differs from the plant's 1\.0 s"),
    (lambda: _loop(plant=G2, model=G2), r"disturbance: expected 2 output rows, got 1"),
    (lambda: _loop(plant=TFMatrix.siso(DiscreteTF(np.r_[1.0], np.r_[1.0]), 1.0)), r"plant: every element must be strictly proper \(b >= 1 samples, the ZOH sample counted\), got delays \[\[0\]\]"),
    (lambda: simulate(_loop(), 10, hold=["u9"]), r"hold: unknown input 'u9'; inputs are \['u'\]"),
    (lambda: simulate(_loop(), 0), r"n_samples: expected an integer >= 1, got 0"),
    (lambda: simulate(_loop(), 10, reps=0), r"reps: expected None or an integer >= 1, got 0"),
    (lambda: simulate(_loop(), 10, burn_in=-1), r"burn_in: expected 'auto' or an integer >= 0, got -1"),
    (lambda: simulate(_loop(), 10, setpoint=np.ones(3)), r"setpoint: expected an array broadcastable to \(1, 10\), got shape \(3,\)"),
    (lambda: simulate(_loop(), 10, method="fast"), r"method: expected 'auto', 'step' or 'filter', got 'fast'"),
    (lambda: get_scenario("shell-dmc").simulate(10, method="filter"), r"method: 'filter' needs a SISO loop with a transfer-function controller and no held inputs"),
    (lambda: run_signals(_loop(), np.zeros((1, 1, 5)), np.zeros((1, 1, 4)), np.zeros((1, 1, 5))),
     r"v, r, ud: expected shapes \(reps, 1, N\), \(reps, 1, N\), \(reps, 1, N\), got \(1, 1, 5\), \(1, 1, 4\), \(1, 1, 5\)"),
    # mismatch.py
    (lambda: Mismatch(0, 0, gain_ratio=0.0), r"gain_ratio: expected a finite ratio > 0, got 0\.0"),
    (lambda: Mismatch(0, 0, extra_lag_s=-1.0), r"extra_lag_s: expected a time constant >= 0, got -1\.0"),
    (lambda: Mismatch(0, 0, dead_time_samples=1.5), r"dead_time_samples: expected an integer, got 1\.5"),
    (lambda: get_scenario("fopdt-imc", mismatch="G11:dead_time_s=-6"), r"dead_time_s: the plant's dead time would become -1\.0 s \(< 0\)"),
    (lambda: get_scenario("mimo-3x3", mismatch="G13:gain=2"), r"mismatch y1/u3: the element is zero; give the plant element with replace= to add an interaction"),
    (lambda: get_scenario("harris-example", mismatch="G11:tau=2"), r"mismatch y/u: dead_time_s, tau_ratio and extra_lag_s need a continuous-time element"),
    (lambda: get_scenario("mimo-3x3", mismatch="G13:missing"), r"mismatch y1/u3: missing_interaction needs a non-zero plant element G_ij"),
    (lambda: get_scenario("mimo-3x3", mismatch="y7/u1:gain=2"), r"mismatch output: unknown name 'y7'; expected one of \['y1', 'y2', 'y3'\]"),
    (lambda: get_scenario("mimo-3x3", mismatch="G19:gain=2"), r"mismatch input: index 8 outside 0\.\.2"),
    (lambda: parse_mismatch("G1:gain=2"), r"mismatch: expected 'G<i><j>:\.\.\.' or '<output>/<input>:\.\.\.' or a preset"),
    (lambda: parse_mismatch("G11:speed=2"), r"mismatch: unknown key 'speed' in 'G11:speed=2'"),
    (lambda: parse_mismatch("G11:gain=abc"), r"mismatch: cannot read 'gain=abc' in 'G11:gain=abc'"),
    # scenarios.py
    (lambda: get_scenario("fopdt-imc").simulate(), r"n_samples, duration_s: give exactly one of them"),
    (lambda: get_scenario("fopdt-imc").simulate(duration_s=0.2), r"duration_s: 0\.2 s is shorter than one sample \(1\.0 s\)"),
    (lambda: get_scenario("fopdt-imc", mismatch="G11:missing"), r"mismatch: a SISO IMC scenario cannot have a zero model \(missing_interaction\)"),
    (lambda: get_scenario("fopdt-imc", horizon=3), r"fopdt-imc: unknown parameter\(s\) \['horizon'\]; expected some of"),
    (lambda: get_scenario("tennessee"), r"name: unknown scenario 'tennessee'; expected one of"),
    # cli/simulate.py
    (lambda: _cli(param=["lambda"]), r"--param: expected KEY=VALUE, got 'lambda'"),
    (lambda: _cli(json=None), r"--mcap / --publish / --json: give at least one destination for the signals"),
    (lambda: _cli(duration=-1.0), r"--duration: expected plant seconds > 0, got -1\.0"),
    (lambda: _cli(batch=0), r"--batch: expected a positive number of samples, got 0"),
    (lambda: _cli(speed=-2.0), r"--speed: expected >= 0 \(0 or inf: as fast as possible\), got -2\.0"),
    (lambda: _cli(prefix="plant/**"), r"--prefix/--area/--loop: expected a plain key expression chunk, got 'plant/\*\*'"),
]


@pytest.mark.parametrize("call, match", CASES, ids=[m[:40] for _, m in CASES])
def test_error_message(call, match):
    with pytest.raises(InvalidParameterError, match=match):
        call()


def test_single_run_has_no_replicates():
    res = simulate(_loop(), 10, seed=0)
    with pytest.raises(IndexError, match=r"replicate: this result holds a single run"):
        res.replicate(0)

"""Randomly damaged inputs through the commands: any exit status but 0, 2 or 3 is a bug (docs/reliability.md).

Historian exports (tests/test_historian_exports.py's styles) with lines deleted, duplicated, swapped or cut,
cells blanked or replaced by junk, stray delimiters, a BOM, CR line ends, NUL bytes; MCAP logs whose payloads
or container bytes are damaged; loop configurations with values of the wrong type or range. Each case runs
``main()`` in-process with fixed seeds. ``CPA_FUZZ_SCALE=20`` multiplies the case counts (the deep run that
found the lone-CR, unclosed-quote and ``kind = []`` crashes).
"""
from __future__ import annotations

import contextlib
import io
import os
import random

import numpy as np
import pytest

from cpa_stream.cli.main import main
from cpa_stream.payload import encode_samples
from recorders.mcap_log import McapLogWriter
from test_files_damaged import LOOPS as LOOP_ONE_SIGNAL

pytestmark = pytest.mark.slow

SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))
EXITS = (0, 2, 3)


def _run(args: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(args)
    return rc, err.getvalue()


def _mutate(text: str, rng: random.Random) -> str:
    lines = text.split("\n")
    delim = next((d for d in (";", "\t", ",") if d in lines[0]), ",")
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(1, max(2, len(lines) - 1))
        cells = lines[i].split(delim)
        k = rng.randrange(len(cells))
        m = rng.randrange(12)
        if m == 0:
            del lines[i]
        elif m == 1:
            lines.insert(i, lines[i])
        elif m == 2:
            j = rng.randrange(1, len(lines) - 1)
            lines[i], lines[j] = lines[j], lines[i]
        elif m == 3:
            lines = lines[:i] + [lines[i][: rng.randrange(max(1, len(lines[i])))]]
        elif m == 4:
            cells[k] = ""
            lines[i] = delim.join(cells)
        elif m == 5:
            cells[k] = rng.choice(["inf", "-inf", "1e309", "NaN", "?", "--", "0x10", "TRUE", "１２", '"', '"x'])
            lines[i] = delim.join(cells)
        elif m == 6:
            lines[i] += rng.choice([",", ";", "\t"])
        elif m == 7:
            lines[0] = "\ufeff" + lines[0]
        elif m == 8:                                     # a lone CR inside a line, or CR LF line ends
            cut = rng.randrange(len(lines[i]) + 1)
            lines[i] = lines[i][:cut] + "\r" + lines[i][cut:] if rng.random() < 0.5 else lines[i] + "\r"
        elif m == 9:
            lines[i] += "\x00"
        elif m == 10:
            lines[i] = "-" + lines[i]
        else:
            lines[i] += "ÄÖü€"
    return "\n".join(lines)


@pytest.mark.parametrize("seed", range(2))
def test_damaged_historian_exports_exit_0_2_or_3(tmp_path, seed):
    import test_historian_exports as exports

    rng = random.Random(seed)
    cfg = exports._config(tmp_path)
    for case in range(30 * SCALE):
        style = rng.choice(list(exports.EXPORTS))
        name, words, write = exports.EXPORTS[style]
        path = tmp_path / name
        path.write_bytes(_mutate(write(words), rng).encode(exports.ENCODING.get(style, "utf-8"), errors="replace"))
        verb = rng.choice([["assess", str(path), "--config", str(cfg), "--quiet", "--json", str(tmp_path / "o.json")],
                           ["info", str(path)], ["init", str(path)]])
        rc, err = _run(verb)
        assert rc in EXITS, f"seed {seed} case {case} ({style}, {verb[0]}): exit {rc}\n{err[-2000:]}"


LOOPS = LOOP_ONE_SIGNAL + 'u = "plant/a/L1/u"\n'      # the damaged-log tests' loop, with its OP
BAD_PAYLOADS = [b"{}", b"[]", b"null", b'{"t":[1,2],"v":[1]}', b'{"t":[1e400],"v":[1]}', b'{"t":["a"],"v":[1]}',
                b'{"t":[1,1],"v":[2,3]}', b'{"t":[5,4],"v":[2,3]}', b'{"t":[1],"v":[1],"q":[7]}', b"", b"\xff\xfe"]


@pytest.mark.parametrize("seed", range(2))
def test_damaged_mcap_logs_exit_0_2_or_3(tmp_path, seed):
    rng, nrng = random.Random(seed), np.random.default_rng(seed)
    (tmp_path / "loops.toml").write_text(LOOPS)
    for case in range(20 * SCALE):
        encoding = rng.choice(["json", "binary"])
        buf = io.BytesIO()
        with McapLogWriter(buf, chunk_size=rng.choice([512, 4096]), compression=rng.choice(["zstd", "none"])) as w:
            for i in range(20):
                for k, sig in enumerate(("y", "u")):
                    t = np.arange(i * 25, (i + 1) * 25, dtype=float)
                    p = encode_samples(t, nrng.standard_normal(25), encoding=encoding)
                    if rng.random() < 0.1:
                        p = rng.choice(BAD_PAYLOADS + [p[: rng.randrange(len(p) + 1)], p + p])
                    w.write(f"plant/a/L1/{sig}", p, log_time_ns=2 * i + k + 1, publish_time_ns=int(t[0] * 1e9))
        data = bytearray(buf.getvalue())
        for _ in range(rng.choice([0, 1, 3])):
            data[rng.randrange(len(data))] = rng.randrange(256)
        path = tmp_path / "log.mcap"
        path.write_bytes(bytes(data[: rng.randrange(len(data))] if rng.random() < 0.2 else data))
        verb = rng.choice([["assess", str(path), "--config", str(tmp_path / "loops.toml"), "--quiet"],
                           ["info", str(path)], ["init", str(path), "--window", "200"],
                           ["replay", str(path), "--config", str(tmp_path / "loops.toml"), "--json", str(tmp_path / "o.json")]])
        rc, err = _run(verb)
        assert rc in EXITS, f"seed {seed} case {case} ({encoding}, {verb[0]}): exit {rc}\n{err[-2000:]}"


VALUES = [0, 1, -1, 3, 199, 200, 10**9, 0.5, -0.0, float("inf"), float("nan"), "aic", "auto", "x", True, [], [1],
          ["percentile"], ["nope"], {"a": 1}]
KEYS = ["window", "hop", "reps", "order", "max_order", "level", "model", "methods", "seed", "threshold", "difference",
        "stationarity", "reorder_samples", "max_backlog", "backlog", "assess_on", "auto_modes", "diagnostics",
        "op_limits", "bogus"]


def _toml(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float) and not np.isfinite(v):
        return "nan" if v != v else "inf"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(map(_toml, v)) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return repr(v)


def test_loop_configurations_with_odd_values_exit_0_2_or_3(tmp_path):
    rng = random.Random(0)
    r = np.random.default_rng(1)
    y = np.convolve(r.standard_normal(650), [1, 0.6, 0.3])[:600]
    data = tmp_path / "d.csv"
    data.write_text("t,y,u\n" + "".join(f"{i},{y[i]:.5f},{r.standard_normal():.5f}\n" for i in range(600)))
    for case in range(60 * SCALE):
        defaults = {"window": 300, "hop": 300, "reps": 30, "max_order": 4, "stationarity": "off"}
        for _ in range(rng.randint(1, 3)):
            defaults[rng.choice(KEYS)] = rng.choice(VALUES)
        text = "[defaults]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in defaults.items())
        text += '[[loop]]\nname = "L1"\nts_s = 1.0\ndelay_samples = 2\ny = "y"\nu = "u"\n'
        (tmp_path / "loops.toml").write_text(text)
        rc, err = _run(["assess", str(data), "--config", str(tmp_path / "loops.toml"), "--quiet"])
        assert rc in EXITS and "Traceback" not in err, f"case {case}: exit {rc}\n{text}\n{err[-2000:]}"

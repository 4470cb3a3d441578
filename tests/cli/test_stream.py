"""``loadid estimate --stream``: an MCAP log fitted window by window gives the whole-log fit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.cli.conftest import invoke


def _numbers(obj, prefix=""):
    """Every number of a JSON document, keyed by its path."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            out.update(_numbers(v, f"{prefix}/{k}"))
        return out
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{prefix}[{i}]"))
        return out
    return {prefix: obj} if isinstance(obj, int | float) and not isinstance(obj, bool) else {}


@pytest.mark.parametrize("extra", [(), ("--model", "stacked"), ("--segment", "1:5")])
def test_streamed_fit_is_the_whole_log_fit(mcap200, extra):
    whole = invoke("estimate", mcap200, "--json", "--no-stream", *extra)
    streamed = invoke("estimate", mcap200, "--json", "--stream", *extra)
    assert whole.exit_code == 0, whole.output
    assert streamed.exit_code == 0, streamed.output
    a, b = json.loads(whole.stdout), json.loads(streamed.stdout)
    assert set(a) == set(b)
    na, nb = _numbers(a), _numbers(b)
    # refinement_step measures the rounding removed by the refinement: summation order only
    keys = [k for k in na if not k.endswith("refinement_step")]
    assert set(na) == set(nb)
    np.testing.assert_allclose([nb[k] for k in keys], [na[k] for k in keys], rtol=1e-8,
                               atol=1e-12)
    assert a["warnings"] == b["warnings"]


def test_stream_needs_an_mcap_and_a_plain_batch_fit(mcap200, log200):
    r = invoke("estimate", log200, "--stream")
    assert r.exit_code == 2 and "--stream reads MCAP files" in r.output
    for extra in (("--poses",), ("--method", "rls"), ("--holdout", "0.2"), ("--consistent",),
                  ("--sequence", "a=0:3")):
        r = invoke("estimate", mcap200, "--stream", *extra)
        assert r.exit_code == 2, (extra, r.output)
        assert "need(s) the whole log" in r.output

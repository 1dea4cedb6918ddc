"""Property tests: any mapping is either a valid design or a DesignError — never a crash."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fabpore.design import design_from_mapping
from fabpore.errors import DesignError

scalars = st.one_of(
    st.integers(-5, 100),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.booleans(),
    st.text(max_size=6),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(
            st.sampled_from(
                ["a", "b", "mu", "sigma", "process", "name", "start", "step", "count", "scale"]
            ),
            inner,
            max_size=4,
        ),
    ),
    max_leaves=8,
)
cloud_keys = ["shape", "center", "n", "radius", "vertices", "offset", "heights", "height_jitter"]


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(cloud_keys), values, max_size=8))
def test_arbitrary_cloud_tables_never_crash(table):
    try:
        d = design_from_mapping({"cloud": [table]}, "prop.toml")
    except DesignError as e:
        assert str(e).startswith("prop.toml")
        return
    pts = d.cloud().points
    assert pts.ndim == 2 and pts.shape[1] == 3 and np.all(np.isfinite(pts))


@settings(max_examples=100, deadline=None)
@given(
    a=st.floats(0.1, 50),
    width=st.floats(0.01, 50),
    n=st.integers(3, 80),
    layers=st.integers(1, 12),
    step=st.floats(0.1, 10),
    t=st.integers(0, 2**31),
)
def test_valid_uniform_designs_generate_inside_their_support(a, width, n, layers, step, t):
    raw = {
        "cloud": [
            {
                "n": n,
                "radius": {"process": "uniform", "a": a, "b": a + width},
                "heights": {"start": 0.0, "step": step, "count": layers},
            }
        ]
    }
    c = design_from_mapping(raw, "p.toml").cloud(realization=t)
    r = np.hypot(c.points[:, 0], c.points[:, 1])
    assert len(c) == n * layers
    assert np.all(r >= a - 1e-9 * (a + width)) and np.all(r <= (a + width) * (1 + 1e-12))
    assert math.isclose(c.z[-1], (layers - 1) * step, rel_tol=1e-12, abs_tol=1e-12)

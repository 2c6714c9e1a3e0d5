"""CSV and xarray / netCDF export: exact round trips, units in the header and in the attributes."""

import importlib.util
import io
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import export

STEPS, K = 7, 2


def _result(cls=jh.Result, **extra):
    rng = np.random.default_rng(3)
    f = dict(
        t=np.arange(STEPS) * 0.01,
        length=30.0 + rng.random(STEPS) / 3,
        tension_bottom=1e5 * rng.standard_normal((STEPS, K)),
        tension_top=np.full((STEPS, K), 1.0 / 3.0),
        torque_top=rng.standard_normal((STEPS, K)) * 1e-300,
        torque_bottom=-rng.random((STEPS, K)) * 1e17,
        conveyance_disp=rng.standard_normal((STEPS, 3)) * 1e-7,
        conveyance_acc=rng.standard_normal((STEPS, 3)),
        slack=rng.random((STEPS, K)) > 0.5,
        mask=rng.random((STEPS, K)),
        deviation=rng.random((STEPS, K)) * 1e-3,
        constraint_residual=rng.random(STEPS) * 1e-16,
        valid=np.arange(STEPS) != 4,
        **extra,
    )
    return cls(**{name: (jnp.asarray(f[name]) if name in f else None) for name in cls._fields})


HEADER = (
    "t_s,length_m,tension_bottom_1_N,tension_bottom_2_N,tension_top_1_N,tension_top_2_N,torque_top_1_Nm,"
    "torque_top_2_Nm,torque_bottom_1_Nm,torque_bottom_2_Nm,u_c_m,theta_c_rad,phi_c_rad,u_c_acc_m_s2,"
    "theta_c_acc_rad_s2,phi_c_acc_rad_s2,slack_1,slack_2,mask_1,mask_2,deviation_1_m,deviation_2_m,"
    "constraint_residual,valid"
)


def _same(res, back):
    for name in res._fields:
        if getattr(res, name) is None:
            continue
        want, got = np.asarray(getattr(res, name)), back[name]
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)  # repr precision: exact


def test_csv_round_trip_exact_with_units(tmp_path):
    res = _result()
    path = export.to_csv(res, tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == HEADER and len(lines) == STEPS + 1
    assert lines[5].split(",")[-1] == "0" and lines[1].split(",")[16] in ("0", "1")  # bools as 0/1
    back, units = export.from_csv(path, with_units=True)
    _same(res, back)
    assert units["tension_bottom"] == "N" and units["torque_top"] == "N m" and units["t"] == "s"
    assert units["conveyance_acc"].startswith("m/s^2 (u_c)")
    rebuilt = jh.Result(**{name: back.get(name) for name in jh.Result._fields})
    np.testing.assert_array_equal(np.asarray(rebuilt.tension_bottom), np.asarray(res.tension_bottom))


def test_csv_without_units_buffer_and_writer(tmp_path):
    res = _result()
    buf = io.StringIO()
    export.to_csv(res, buf, units=False)
    text = buf.getvalue()
    assert text.startswith("t,length,tension_bottom_1,tension_bottom_2,") and ",u_c,theta_c,phi_c,u_c_acc," in text
    _same(res, export.from_csv(io.StringIO(text)))
    calls = []
    export.to_csv(res, tmp_path / "w.csv", writer=lambda p, content: calls.append((p, content)))
    assert calls == [(tmp_path / "w.csv", export.csv_text(res))] and not (tmp_path / "w.csv").exists()


def test_csv_extra_field_and_errors(tmp_path):
    res = _result(equaliser_stroke=np.linspace(0, 1, STEPS * K).reshape(STEPS, K))
    path = export.to_csv(res, tmp_path / "eq.csv")
    assert path.read_text().splitlines()[0].endswith(",valid,equaliser_stroke_1_m,equaliser_stroke_2_m")
    _same(res, export.from_csv(path))
    batched = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), _result())
    with pytest.raises(ValueError, match="single run"):
        export.to_csv(batched, tmp_path / "b.csv")
    (tmp_path / "bad.csv").write_text("t_s,foo\n0,1\n")
    with pytest.raises(ValueError, match="missing columns"):
        export.from_csv(tmp_path / "bad.csv")


def _engine():
    for name, module in (("netcdf4", "netCDF4"), ("scipy", "scipy")):
        if importlib.util.find_spec(module):
            return name
    pytest.skip("neither netCDF4 nor scipy is installed")


def test_xarray_netcdf_round_trip(tmp_path):
    xr = pytest.importorskip("xarray")
    res = _result()
    case = {"params": {"m_c": 20000.0, "rho": [11.5, 11.5]}, "profile": {"kind": "trapezoidal"}}
    ds = export.to_xarray(res, case)
    assert dict(ds.sizes) == {"time": STEPS, "rope": K, "conveyance_dof": 3}
    assert list(ds.conveyance_dof.values) == ["u_c", "theta_c", "phi_c"]
    assert ds.conveyance_disp.sel(conveyance_dof="theta_c").dof_units.item() == "rad"
    path = tmp_path / "run.nc"
    export.to_netcdf(res, path, case, engine=_engine())
    with xr.open_dataset(path, engine=_engine()) as back:
        back.load()
    for name in ds.variables:
        assert back[name].attrs["units"] == ds[name].attrs["units"], name
    np.testing.assert_array_equal(back.time.values, np.asarray(res.t))
    for name in res._fields:
        if name != "t" and getattr(res, name) is not None:  # equaliser_stroke: None without an equaliser
            np.testing.assert_array_equal(back[name].values, np.asarray(getattr(res, name)), err_msg=name)
    assert back.slack.dtype == bool and back.tension_bottom.attrs["units"] == "N"
    assert back.torque_top.attrs["units"] == "N m" and back.time.attrs["units"] == "s"
    assert json.loads(back.attrs["case"]) == case


def test_netcdf_writer_and_missing_xarray(tmp_path, monkeypatch):
    pytest.importorskip("xarray")
    got = {}
    export.to_netcdf(
        _result(), tmp_path / "w.nc", writer=lambda p, data: got.update(path=p, data=data), engine=_engine()
    )
    assert got["path"] == tmp_path / "w.nc" and isinstance(got["data"], bytes) and len(got["data"]) > 100
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray now raises ImportError
    with pytest.raises(ImportError, match=r"jaxhoist\[xarray\]"):
        export.to_xarray(_result())

//! Conversions between Python / numpy values and core types, with errors naming the value.

use crate::errors::ConfigError;
use forearm_push_core::robot::timing::Motion;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use numpy::{PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// A Python value (bool, int, float, str, list, tuple, dict) as a TOML value; anything else,
/// or an int beyond 64 bits, is a `ConfigError` naming the key.
pub fn to_toml(key: &str, value: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if value.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(value.extract()?));
    }
    if value.is_instance_of::<PyInt>() {
        return value.extract().map(toml::Value::Integer).map_err(|_| {
            ConfigError::new_err(format!(
                "config key `{key}` = {value} is out of range: integers must fit in 64 bits"
            ))
        });
    }
    if value.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(value.extract()?));
    }
    if value.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(value.extract()?));
    }
    if let Ok(dict) = value.cast::<PyDict>() {
        return Ok(toml::Value::Table(dict_to_toml(key, dict)?));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items = value
            .try_iter()?
            .map(|item| to_toml(key, &item?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    // numpy scalars and arrays: through their Python equivalents.
    if value.hasattr("tolist")? {
        return to_toml(key, &value.call_method0("tolist")?);
    }
    Err(ConfigError::new_err(format!(
        "config key `{key}`: unsupported value {} of type {}",
        value.repr()?,
        value.get_type().name()?
    )))
}

fn dict_entries(dict: &Bound<'_, PyDict>) -> PyResult<Vec<(String, toml::Value)>> {
    dict.iter()
        .map(|(k, v)| {
            let key: String = k
                .extract()
                .map_err(|_| ConfigError::new_err(format!("config key {k} is not a string")))?;
            let value = to_toml(&key, &v)?;
            Ok((key, value))
        })
        .collect()
}

fn dict_to_toml(key: &str, dict: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let entries = dict_entries(dict)
        .map_err(|e| ConfigError::new_err(format!("config section `{key}`: {e}")))?;
    Ok(entries.into_iter().collect())
}

/// `value` as a count, or a `ValueError` naming `name` when it is negative (pyo3 would
/// raise an `OverflowError` that names nothing).
pub fn count(name: &str, value: i64) -> PyResult<usize> {
    usize::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name} = {value} is out of range: >= 0")))
}

/// A joint vector of exactly 6 finite values.
pub fn joints(name: &str, q: PyReadonlyArray1<'_, f64>) -> PyResult<[f64; 6]> {
    let q = q.as_array();
    if q.len() != 6 {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (6,), got ({},)",
            q.len()
        )));
    }
    let out: [f64; 6] = std::array::from_fn(|i| q[i]);
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}[{i}] = {} is not finite",
            out[i]
        )));
    }
    Ok(out)
}

/// A finite 2D point.
pub fn point(name: &str, p: PyReadonlyArray1<'_, f64>) -> PyResult<[f64; 2]> {
    let p = p.as_array();
    if p.len() != 2 || !p.iter().all(|v| v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name} must be 2 finite numbers, got {:?}",
            p.to_vec()
        )));
    }
    Ok([p[0], p[1]])
}

/// A (4, 4) homogeneous transform with a proper rotation.
pub fn pose(name: &str, m: PyReadonlyArray2<'_, f64>) -> PyResult<Isometry3<f64>> {
    let m = m.as_array();
    if m.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (4, 4), got {:?}",
            m.shape()
        )));
    }
    if !m.iter().all(|v| v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name} has a non-finite entry"
        )));
    }
    let r = Matrix3::from_fn(|i, j| m[[i, j]]);
    let orthonormal = (r.transpose() * r - Matrix3::identity()).abs().max() < 1e-6;
    let bottom = [m[[3, 0]], m[[3, 1]], m[[3, 2]], m[[3, 3]]] == [0.0, 0.0, 0.0, 1.0];
    if !orthonormal || r.determinant() < 0.0 || !bottom {
        return Err(PyValueError::new_err(format!(
            "{name} is not a rigid transform (rotation not orthonormal, or bottom row not [0, 0, 0, 1])"
        )));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    let t = Translation3::from(Vector3::new(m[[0, 3]], m[[1, 3]], m[[2, 3]]));
    Ok(Isometry3::from_parts(t, rot))
}

/// A transform as a (4, 4) float64 array.
pub fn pose_array<'py>(py: Python<'py>, iso: &Isometry3<f64>) -> Bound<'py, PyArray2<f64>> {
    let h = iso.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| h[(i, j)]).collect())
        .collect();
    PyArray2::from_vec2(py, &rows).expect("4 rows of 4")
}

/// An (n, 2) float64 array as points.
pub fn points(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 2]>> {
    let a = a.as_array();
    if a.ncols() != 2 {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (n, 2), got {:?}",
            a.shape()
        )));
    }
    Ok(a.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

/// Points as an (n, 2) float64 array.
pub fn points_array<'py>(py: Python<'py>, pts: &[[f64; 2]]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    numpy::PyArray1::from_vec(py, flat)
        .reshape([pts.len(), 2])
        .expect("n x 2 elements")
}

/// Joint vectors as a (n, 6) float64 array.
pub fn joints_array<'py>(py: Python<'py>, qs: &[[f64; 6]]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = qs.iter().flatten().copied().collect();
    numpy::PyArray1::from_vec(py, flat)
        .reshape([qs.len(), 6])
        .expect("n x 6 elements")
}

/// A motion's name in dicts: "toapproach", "descend", "sweep", ...
pub fn motion_name(motion: Motion) -> String {
    format!("{motion:?}").to_lowercase()
}

//! Rust numbers as numpy arrays: vectors moved into numpy without a copy, matrices laid out
//! row-major as numpy expects (nalgebra's are column-major).

use nalgebra::{Complex, DMatrix, DVector};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;

/// A float64 vector in numpy.
pub type Array1<'py> = Bound<'py, PyArray1<f64>>;
/// A float64 matrix in numpy.
pub type Array2<'py> = Bound<'py, PyArray2<f64>>;

/// A vector handed to numpy (no copy).
pub fn vector<'py, T: numpy::Element>(py: Python<'py>, v: Vec<T>) -> Bound<'py, PyArray1<T>> {
    v.into_pyarray(py)
}

/// `rows` wrenches (force then torque) as a `rows × 6` array.
pub fn wrenches<'py>(py: Python<'py>, rows: &[[f64; 6]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    flat.into_pyarray(py).reshape([rows.len(), 6])
}

/// A flat row-major buffer as an array of `shape`.
pub fn shaped<'py>(
    py: Python<'py>,
    flat: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    flat.into_pyarray(py).reshape(shape)
}

/// A matrix as a 2-D array.
pub fn matrix<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = m.transpose().as_slice().to_vec();
    flat.into_pyarray(py).reshape([m.nrows(), m.ncols()])
}

/// A column vector as a 1-D array.
pub fn column<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    v.as_slice().to_vec().into_pyarray(py)
}

/// Complex values as a complex128 array.
pub fn complex<'py>(py: Python<'py>, v: Vec<Complex<f64>>) -> Bound<'py, PyArray1<Complex<f64>>> {
    v.into_pyarray(py)
}

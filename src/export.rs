//! Export of the forward model's work for independent reimplementations (crosscheck/): the pixel
//! geometry, every sample point with its weight, and the Rust values and derivatives, as NumPy `.npy`
//! files (little-endian f64, C order) plus a JSON description.

use crate::derivatives::seed_sigma;
use crate::forward::ImageIntegral;
use crate::io::{WriteError, write_bytes_atomic};
use crate::material::Material;
use crate::models::BssrdfModel;
use crate::scalar::{Grad2, grad2_parts};
use std::path::Path;

/// Encode a 2-D f64 array of `rows x columns` values (row-major) as a `.npy` file (format 1.0).
pub fn npy_f64(rows: usize, columns: usize, data: &[f64]) -> Vec<u8> {
    assert_eq!(rows * columns, data.len(), "npy: shape and data disagree");
    let mut header =
        format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {columns}), }}");
    // The magic string, version, header length and header are padded to a multiple of 64 bytes,
    // ending with a newline.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 8 * data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

/// Write the sample set of `forward` and the values of `model` at `material` into `dir`:
///
/// * `pixels.npy` (P x 12): pixel index, x_o (3), n_o (3), w_o (3), T21, offset of the first sample;
/// * `samples.npy` (S x 7): x_i (3), n_i (3), weight `E T12 (n_i . w_L) dA / pdf`;
/// * `rust.npy` (P x 3): L, dL/dsigma_a, dL/dsigma_s of every computed pixel, with
///   `L = T21 sum_k weight_k S_d(x_i,k; x_o)`;
/// * `meta.json`: the material, the light direction and irradiance, the sphere, eta, g, the model and
///   the integrator.
pub fn write_sample_set<M: BssrdfModel>(
    dir: &Path,
    forward: &ImageIntegral,
    model: &M,
    material: &Material,
) -> Result<(usize, usize), WriteError> {
    let sets = forward.pixel_samples();
    let context = forward.context();
    let (mut pixels, mut samples) = (Vec::new(), Vec::new());
    let mut offset = 0usize;
    for (px, set) in &sets {
        let v = px.view;
        pixels.extend_from_slice(&[
            px.index as f64,
            v.xo.x,
            v.xo.y,
            v.xo.z,
            v.no.x,
            v.no.y,
            v.no.z,
            v.wo.x,
            v.wo.y,
            v.wo.z,
            px.t21,
            offset as f64,
        ]);
        for s in set {
            let xi = context.center + context.radius * s.ni;
            samples.extend_from_slice(&[xi.x, xi.y, xi.z, s.ni.x, s.ni.y, s.ni.z, s.weight]);
        }
        offset += set.len();
    }
    let c = seed_sigma(material).coefficients();
    let image: Vec<Grad2> = forward.evaluate(model, &c);
    let mut rust = Vec::new();
    for (px, _) in &sets {
        let v = image[px.index];
        let [da, ds] = grad2_parts(&v);
        rust.extend_from_slice(&[v.re, da, ds]);
    }
    let meta = serde_json::json!({
        "model": model.name(),
        "sigma_a": material.sigma_a,
        "sigma_s": material.sigma_s,
        "g": material.g,
        "eta": material.eta,
        "light_direction": context.w_l.to_array(),
        "irradiance": context.irradiance,
        "sphere_center": context.center.to_array(),
        "sphere_radius": context.radius,
        "width": forward.scene().camera.width,
        "height": forward.scene().camera.height,
        "integrator": forward.config().kind.name(),
        "samples_per_pixel": forward.config().samples,
        "computed_pixels": sets.len(),
        "total_samples": offset,
        "pixels_columns": ["index", "xo_x", "xo_y", "xo_z", "no_x", "no_y", "no_z", "wo_x", "wo_y", "wo_z", "t21", "first_sample"],
        "samples_columns": ["xi_x", "xi_y", "xi_z", "ni_x", "ni_y", "ni_z", "weight"],
        "rust_columns": ["L", "dL_dsigma_a", "dL_dsigma_s"],
    });
    let n = sets.len();
    write_bytes_atomic(&dir.join("pixels.npy"), &npy_f64(n, 12, &pixels))?;
    write_bytes_atomic(&dir.join("samples.npy"), &npy_f64(offset, 7, &samples))?;
    write_bytes_atomic(&dir.join("rust.npy"), &npy_f64(n, 3, &rust))?;
    let mut text = serde_json::to_string_pretty(&meta).expect("plain JSON");
    text.push('\n');
    write_bytes_atomic(&dir.join("meta.json"), text.as_bytes())?;
    Ok((n, offset))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_describes_the_array() {
        let bytes = npy_f64(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
        assert!(header.contains("'shape': (2, 3)") && header.ends_with('\n'));
        let first = f64::from_le_bytes(bytes[10 + header_len..18 + header_len].try_into().unwrap());
        assert_eq!(first, 1.0);
        assert_eq!(bytes.len(), 10 + header_len + 48);
    }
}

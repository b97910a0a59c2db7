//! Linear input only: a PNG or TIFF is read as radiance only where it is declared linear (16-bit or
//! float samples) or decoded as sRGB; an 8-bit image, one that says it is sRGB-encoded, and any PNG or
//! TIFF not declared are refused with the reason, by the library, `sssfit fit` and `sssfit locate`.

use crate::common::cli::{assert_success, predict_observation, sssfit};
use sssfit::image::{Decoding, ImageError, read_exr, read_image};
use std::path::Path;

/// Write a grey PNG of `bits` (8 or 16) from values in [0, 1], with an sRGB chunk if `srgb`.
fn write_png(path: &Path, w: usize, h: usize, values: &[f64], bits: u8, srgb: bool) {
    let file = std::fs::File::create(path).unwrap();
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    encoder.set_color(png::ColorType::Grayscale);
    if srgb {
        encoder.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    }
    let bytes: Vec<u8> = if bits == 16 {
        encoder.set_depth(png::BitDepth::Sixteen);
        values
            .iter()
            .flat_map(|&v| ((v * 65535.0).round() as u16).to_be_bytes())
            .collect()
    } else {
        encoder.set_depth(png::BitDepth::Eight);
        values.iter().map(|&v| (v * 255.0).round() as u8).collect()
    };
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(&bytes).unwrap();
}

fn ramp(n: usize) -> Vec<f64> {
    (0..n).map(|k| k as f64 / (n - 1) as f64).collect()
}

#[test]
fn a_linear_16_bit_png_or_tiff_is_read_as_its_values() {
    let dir = tempfile::tempdir().unwrap();
    let v = ramp(6 * 4);
    let png = dir.path().join("linear.png");
    write_png(&png, 6, 4, &v, 16, false);
    let image = read_image(&png, Decoding::Linear).unwrap();
    let y = image.channel("Y").unwrap();
    for (a, b) in y.iter().zip(&v) {
        assert!((*a as f64 - b).abs() <= 0.5 / 65535.0 + 1e-7, "{a} vs {b}");
    }
    // TIFF: 16-bit grey.
    let tif = dir.path().join("linear.tif");
    let samples: Vec<u16> = v.iter().map(|&x| (x * 65535.0).round() as u16).collect();
    let mut file = std::fs::File::create(&tif).unwrap();
    let mut encoder = tiff::encoder::TiffEncoder::new(&mut file).unwrap();
    encoder
        .write_image::<tiff::encoder::colortype::Gray16>(6, 4, &samples)
        .unwrap();
    let image = read_image(&tif, Decoding::Linear).unwrap();
    assert_eq!(image.channel("Y").unwrap(), y);
    // sRGB decoding: 0.5 encoded is 0.214 linear.
    let mid = dir.path().join("mid.png");
    write_png(&mid, 1, 1, &[0.5], 8, true);
    let image = read_image(&mid, Decoding::Srgb).unwrap();
    let lin = image.channel("Y").unwrap()[0] as f64;
    let want = ((128.0 / 255.0 + 0.055) / 1.055f64).powf(2.4);
    assert!((lin - want).abs() < 1e-6, "{lin} vs {want}");
}

#[test]
fn images_not_declared_linear_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let v = ramp(16);
    let eight = dir.path().join("eight.png");
    write_png(&eight, 4, 4, &v, 8, false);
    let tagged = dir.path().join("tagged.png");
    write_png(&tagged, 4, 4, &v, 16, true);
    let plain = dir.path().join("plain.png");
    write_png(&plain, 4, 4, &v, 16, false);
    let message = |e: ImageError| e.to_string();
    let e = message(read_image(&plain, Decoding::Refuse).unwrap_err());
    assert!(
        e.contains("not declared linear") && e.contains("--linear"),
        "{e}"
    );
    let e = message(read_image(&eight, Decoding::Linear).unwrap_err());
    assert!(e.contains("8-bit") && e.contains("--srgb"), "{e}");
    let e = message(read_image(&tagged, Decoding::Linear).unwrap_err());
    assert!(e.contains("sRGB chunk"), "{e}");
    assert!(read_image(&eight, Decoding::Srgb).is_ok());
    // An OpenEXR file has no encoding to decode.
    let exr = dir.path().join("radiance.exr");
    sssfit::image::write_exr(&exr, 4, 4, &[("R", &v[..])]).unwrap();
    assert!(read_exr(&exr).is_ok());
    let e = message(read_image(&exr, Decoding::Srgb).unwrap_err());
    assert!(e.contains("linear by definition"), "{e}");
    // Neither OpenEXR, PNG nor TIFF.
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not an image").unwrap();
    let e = message(read_image(&text, Decoding::Linear).unwrap_err());
    assert!(e.contains("neither OpenEXR, PNG nor TIFF"), "{e}");
}

#[test]
fn fit_and_locate_read_a_16_bit_png_only_when_told_it_is_linear() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    std::fs::write(
        p("scene.toml"),
        "[sphere]\nradius = 5.0\n[camera]\nwidth = 48\nheight = 48\n",
    )
    .unwrap();
    assert_success(&predict_observation(
        &p("scene.toml"),
        &dir.path().join("radiance.exr"),
        &["--samples", "64"],
    ));
    // The prediction, times 4 (an exposure the fit estimates), as a 16-bit PNG.
    let exr = read_exr(&dir.path().join("radiance.exr")).unwrap();
    let r: Vec<f64> = exr
        .channel("R")
        .unwrap()
        .iter()
        .map(|&x| 4.0 * x as f64)
        .collect();
    assert!(r.iter().cloned().fold(0.0, f64::max) < 1.0);
    write_png(&dir.path().join("photo.png"), 48, 48, &r, 16, false);
    let (scene, photo, report) = (p("scene.toml"), p("photo.png"), p("fit.json"));
    let fit = |extra: &[&str]| {
        let mut args = vec![
            "-q",
            "fit",
            "--scene",
            &scene,
            "--observed",
            &photo,
            "--model",
            "directional",
            "--samples",
            "64",
            "--exposure",
            "free",
            "--report",
            &report,
        ];
        args.extend_from_slice(extra);
        sssfit(&args)
    };
    let refused = fit(&[]);
    assert_eq!(refused.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("not declared linear"), "{stderr}");
    assert!(!dir.path().join("fit.json").exists());
    assert_success(&fit(&["--linear"]));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("fit.json")).unwrap()).unwrap();
    let c = &report["channels"][0];
    for (key, truth) in [("sigma_a", 0.02), ("sigma_s", 0.6), ("exposure", 4.0)] {
        let v = c[key].as_f64().unwrap();
        assert!(
            (v / truth - 1.0).abs() < 1e-3,
            "{key} = {v} against {truth}"
        );
    }
    // locate: the same rule.
    let out = sssfit(&[
        "locate",
        "--observed",
        &p("photo.png"),
        "--radius",
        "5",
        "--light-angle",
        "45",
        "--out",
        &p("located.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--linear"));
    assert!(!dir.path().join("located.toml").exists());
}

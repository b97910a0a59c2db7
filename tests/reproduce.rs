//! `sssfit reproduce --quick` end to end: every output exists and parses, and a second run uses the
//! cached observations.

use crate::common::cli::assert_success;
use serde_json::Value;
use std::process::Command;

#[test]
fn the_quick_reproduction_writes_every_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_sssfit"))
            .args(["-q", "reproduce", "--quick", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = run();
    assert_success(&first);
    // The tables: four radii times two ground truths, the two dipoles and the path model.
    for stem in ["table2", "table3", "table_path"] {
        let json: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("{stem}.json"))).unwrap(),
        )
        .unwrap();
        let rows = json.as_array().unwrap();
        assert_eq!(rows.len(), 8, "{stem}");
        for row in rows {
            let fit = &row["fit"];
            for key in [
                "sigma_a",
                "sigma_s",
                "e_prime",
                "iterations",
                "wall_seconds",
            ] {
                assert!(fit[key].is_number(), "{stem}: {key} in {fit}");
            }
            assert!(
                fit["sigma_a"].as_f64().unwrap() > 0.0 && fit["sigma_s"].as_f64().unwrap() > 0.0
            );
            // Only the path model's fits carry its records.
            assert_eq!(
                fit["path"]["records"].is_array(),
                stem == "table_path",
                "{stem}: {fit}"
            );
        }
        let csv = std::fs::read_to_string(out.join(format!("{stem}.csv"))).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 9, "{stem}.csv");
        let columns = lines[0].split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == columns));
        let md = std::fs::read_to_string(out.join(format!("{stem}.md"))).unwrap();
        assert!(
            // The paper's values beside its own tables only: Table 2's R = 1 mm sigma_a, Table 3's
            // sigma_s (the path model has no paper values).
            md.contains("| 0.001 | 0.3 | 100 |")
                && md.contains("0.2895") == (stem == "table2")
                && md.contains("0.2938") == (stem == "table3"),
            "{md}"
        );
    }
    // The figures are PNG files.
    for name in [
        "fig3_profiles_R1.png",
        "fig3_profiles_R5.png",
        "fig3_profiles_R10.png",
        "fig3_profiles_R100.png",
        "fig4_images.png",
        "fig5_error_maps.png",
        "fig4_images_sigma_a_0.01.png",
        "fig5_error_maps_sigma_a_0.01.png",
    ] {
        let bytes = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
    }
    // The summary links every file, and every link exists.
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for link in summary
        .split("](")
        .skip(1)
        .map(|s| s.split(')').next().unwrap())
    {
        assert!(out.join(link).exists(), "summary links a missing {link}");
    }
    // Eight observations in the cache; a second run renders nothing and gives the same tables.
    let cached = std::fs::read_dir(out.join("cache"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "exr")
        })
        .count();
    assert_eq!(cached, 8);
    // At each radius the truth sigma_a = 0.01 is reweighted from the paths of sigma_a = 0.001 (one
    // render per radius), and its key says so.
    let reweighted = std::fs::read_dir(out.join("cache"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".key.txt"))
        .filter(|p| {
            let key = std::fs::read_to_string(p).unwrap();
            key.contains("sigma_a=0.01 ") && key.contains("reweighted from sigma_a=0.001")
        })
        .count();
    assert_eq!(reweighted, 4);
    let table = std::fs::read_to_string(out.join("table2.csv")).unwrap();
    let second = run();
    assert_success(&second);
    let again = std::fs::read_to_string(out.join("table2.csv")).unwrap();
    let strip = |t: &str| {
        t.lines()
            .map(|l| l.rsplitn(3, ',').nth(2).unwrap().to_string())
            .collect::<Vec<_>>()
    };
    // Identical estimates (the wall times differ).
    assert_eq!(strip(&table), strip(&again));
}

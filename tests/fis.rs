//! `swarm fis`: evaluating, showing and plotting the controllers.
//!
//! The plot tests need DejaVu Sans (Debian's fonts-dejavu-core, which .ci/run installs where it
//! is missing) or a font named by ORCA_SWARM_FONT.

use crate::util::*;

#[test]
fn eval_takes_arguments_or_csv_rows_alike() {
    let one = swarm(&["fis", "eval", "flc1", "10", "180", "300"], "");
    assert!(one.status.success(), "{}", stderr(&one));
    let rows = swarm(&["fis", "eval", "flc1"], "10,180,300\n90,10,-300\n");
    assert!(rows.status.success(), "{}", stderr(&rows));
    let lines: Vec<f64> = stdout(&rows).lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(stdout(&one).trim().parse::<f64>().unwrap(), lines[0]);
    // Near, fast, accelerating: more than half; far, slow, slowing: less.
    assert!(lines[0] > 0.5 && lines[1] < 0.5, "{lines:?}");
}

#[test]
fn eval_rejects_a_bad_row_by_its_line() {
    let output = swarm(&["fis", "eval", "flc2"], "10,2,0\n10,x,0\n");
    assert!(!output.status.success());
    assert!(stderr(&output).contains("stdin line 2"), "{}", stderr(&output));
}

#[test]
fn a_malformed_fis_file_names_its_line() {
    let dir = scratch("bad-fis");
    let path = dir.join("bad.fis");
    let text = agent::controllers::FLC1.replace("NumMFs=4", "NumMFs=five");
    std::fs::write(&path, text).unwrap();
    let output = swarm(&["fis", "show", path.to_str().unwrap()], "");
    assert!(!output.status.success());
    assert!(stderr(&output).contains("line 17"), "{}", stderr(&output));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn show_prints_every_rule_in_words() {
    let output = swarm(&["fis", "show", "flc2"], "");
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    assert_eq!(text.lines().filter(|l| l.contains(". if ")).count(), 36);
    assert!(text.contains("if velocity is VF and density is Low and acceleration is Acc then expected_velocity is g"));
}

#[test]
fn surface_writes_an_svg() {
    let dir = scratch("surface");
    let path = dir.join("flc1.svg");
    let output = swarm(
        &[
            "fis",
            "surface",
            "flc1",
            "--out",
            path.to_str().unwrap(),
            "--points",
            "11",
        ],
        "",
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.matches("<polygon").count() >= 100);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn surface_writes_a_png() {
    let dir = scratch("surface-png");
    let path = dir.join("flc2.png");
    let output = swarm(
        &[
            "fis",
            "surface",
            "flc2",
            "--out",
            path.to_str().unwrap(),
            "--x",
            "1",
            "--y",
            "3",
        ],
        "",
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let png = std::fs::read(&path).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn surface_refuses_an_unknown_picture_format() {
    let output = swarm(&["fis", "surface", "flc1", "--out", "surface.bmp"], "");
    assert!(!output.status.success());
    assert!(stderr(&output).contains(".svg or .png"), "{}", stderr(&output));
}

//! `ecnp report` end to end: figures as PNG and SVG, a self-contained page with the claims table, and
//! the page rendered by headless Chromium (Debian's `chromium`, which CI installs).

use std::path::Path;
use std::process::Command;

use ecnp_core::results::{
    ExperimentResult, ResultRow, RobotCell, RobotResult, RowCondition, RowNoise,
};

fn row(cond: &str, seed: u64, sigma: f64, retained: f64) -> ResultRow {
    ResultRow {
        model_key: format!("{cond}{seed}"),
        arch: Some(ecnp_core::arch::ArchKind::Pipeline),
        depth: Some(2),
        norm: None,
        width: None,
        condition: RowCondition::parse_trained(cond).expect("a condition's name"),
        e0: (cond == "conservation").then_some(64.0),
        seed,
        noise: RowNoise::Noise(ecnp_core::NoiseKind::Gaussian),
        level: sigma,
        boundaries: Some(ecnp_core::noise::Boundaries::First),
        snr_matched: false,
        budget: Default::default(),
        snr_scale: None,
        accuracy: 0.6 * retained,
        clean_accuracy: 60.0,
        retained,
        draws: None,
        non_finite: None,
    }
}

fn write_results(dir: &Path) {
    let mut rows = vec![];
    for seed in [1, 2, 3] {
        for (s, b, c) in [
            (0.0, 100.0, 100.0),
            (0.2, 40.0 + seed as f64, 85.0 - seed as f64),
        ] {
            rows.push(row("baseline", seed, s, b));
            rows.push(row("conservation", seed, s, c));
        }
    }
    let e1 = ExperimentResult {
        init: "pytorch".into(),
        preset: "smoke".into(),
        preset_changes: vec!["epochs 30 → 1".into()],
        seeds: vec![1, 2, 3],
        epochs: 1,
        train_images: 200,
        test_images: 200,
        normalization: ([0.5; 3], [0.25; 3]),
        device: "Cpu".into(),
        threads: 2,
        rows,
        ..ExperimentResult::new("exp1", "Experiment 1", ecnp_core::results::TableKind::Seeds)
    };
    let cell = |noise: &str, sigma: f64, seam: &str, s: u64| RobotCell {
        noise: noise.into(),
        sigma,
        seam: seam.into(),
        successes: s,
        trials: 90,
        per_run: vec![s / 3; 3],
        placed: s,
        mean_attempts: 1.2,
        wilson_lo: 0.3,
        wilson_hi: 0.7,
    };
    let e5 = RobotResult {
        experiment: "exp5".into(),
        schema: ecnp_core::results::SCHEMA,
        title: "Experiment 5".into(),
        // One preset in the folder: one claims table (several give them side by side).
        preset: "smoke".into(),
        preset_changes: vec![],
        seeds: vec![1, 2, 3],
        trials_per_run: 30,
        e0: 0.4261,
        p_clean: [0.5, 0.0, 0.4197],
        max_attempts: 2,
        cells: vec![
            cell("depth_drift", 0.04, "off", 40),
            cell("depth_drift", 0.04, "conservation", 60),
        ],
        paper: vec![],
        perception: vec![],
        pairs: vec![],
        workspace: None,
    };
    let r = dir.join("results");
    std::fs::create_dir_all(&r).unwrap();
    std::fs::write(r.join("exp1.json"), serde_json::to_vec(&e1).unwrap()).unwrap();
    std::fs::write(r.join("exp5.json"), serde_json::to_vec(&e5).unwrap()).unwrap();
}

#[test]
fn report_builds_and_renders_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    write_results(tmp.path());
    let out = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["report", "--results"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rep = tmp.path().join("report");
    for f in [
        "figure1.png",
        "figure1.svg",
        "figure3.png",
        "figure3.svg",
        "index.html",
    ] {
        assert!(rep.join(f).is_file(), "{f}");
    }
    let svg = std::fs::read_to_string(rep.join("figure1.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("Exp 1: retained vs σ"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    let png = std::fs::read(rep.join("figure1.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let html = std::fs::read_to_string(rep.join("index.html")).unwrap();
    assert!(
        html.contains("data:image/png;base64,"),
        "figures are inline"
    );
    assert!(!html.contains("src=\"figure"), "no external images");
    // Exp 1's gap here is 83 − 42 = +41 pp, Welch's interval over 3 seeds [38.7, 43.3] excludes
    // zero with the paper's sign, ours − the paper's +42.3 ± 1.5 (5 seeds each side of its
    // difference) is −1.3 pp, 90% [−3.2, 0.6] within the margin ±10.6 (a quarter of 42.3), and
    // Welch's p 9.4e-7 is below the paper's 0.001: reproduced; Exp 4 has no result.
    let row = "<td>+41.0 pp [38.7, 43.3]</td><td>-1.3 pp, 90% [-3.2, 0.6], 95% [-3.7, 1.1]</td><td>±10.6 pp</td><td>±2.3 pp</td><td>ours: Welch over n = 3 and 3 seeds; \
               paper: ±1.0 over 5 seeds (sample SD), ±1.1 over 5 seeds (sample SD); Welch p = 9.4e-7 (the paper's p &lt; 0.001)</td><td>smoke</td><td class=\"holds\">reproduced</td><td></td>";
    assert!(
        html.contains(row),
        "claims row: {}",
        &html[html.find("<td>+41.0 pp").unwrap_or(0)..]
            [..900.min(html.len() - html.find("<td>+41.0 pp").unwrap_or(0))]
    );
    // The reproduction summary heads the page, computed from the results.
    assert!(
        html.contains(
            "<h2 id=\"summary\">Reproduction summary</h2>\n<dl class=\"summary\">\n<dt>Scope</dt>"
        ),
        "summary"
    );
    assert!(
        html.contains("<p><b>Verdicts of the "),
        "the counts head the table, saying how many claims they count"
    );
    assert!(html.contains(">not run</td>"));
    // Every link of the page's contents line lands on a section, run or not.
    let nav = &html[html.find("<nav>").unwrap()..html.find("</nav>").unwrap()];
    for target in nav
        .split("href=\"#")
        .skip(1)
        .map(|t| &t[..t.find('"').unwrap()])
    {
        assert!(
            html.contains(&format!("id=\"{target}\"")),
            "no section #{target}"
        );
    }
    assert_eq!(
        nav.matches("href=").count(),
        12,
        "Headline, Summary, Claims, Exp 1–3, 4, 4 by width, 5, the controls, E0, the theory, fidelity, beyond the paper"
    );
    // The headline claims open the page, before the summary.
    assert!(html.find("<h2 id=\"headline\">").unwrap() < html.find("<h2 id=\"summary\">").unwrap());

    let chromium = ["chromium", "chromium-browser"]
        .into_iter()
        .find(|c| Command::new(c).arg("--version").output().is_ok());
    let Some(chromium) = chromium else {
        panic!(
            "Debian's chromium is needed for this test: apt-get install chromium (CI installs it)"
        );
    };
    let profile = tmp.path().join("profile");
    let shot = tmp.path().join("shot.png");
    let url = format!("file://{}", rep.join("index.html").display());
    let flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ];
    let dom = Command::new(chromium)
        .args(flags)
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.contains("<h2 id=\"claims\">Claims</h2>") && dom.matches("<img").count() >= 2,
        "rendered DOM lacks the page"
    );
    let s = Command::new(chromium)
        .args(flags)
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1280,1600")
        .arg(&url)
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    // Not blank: a blank white 1280×1600 PNG compresses to a few kB; the page with figures does not.
    let size = std::fs::metadata(&shot).unwrap().len();
    assert!(size > 60_000, "screenshot of {size} bytes looks blank");
}

#[test]
fn two_run_folders_give_one_page_and_one_claims_document() {
    let (smoke, paper) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_results(smoke.path());
    write_results(paper.path());
    let e1 = paper.path().join("results/exp1.json");
    let mut r: ExperimentResult = serde_json::from_slice(&std::fs::read(&e1).unwrap()).unwrap();
    r.preset = "paper".into();
    r.preset_changes.clear();
    std::fs::write(&e1, serde_json::to_vec(&r).unwrap()).unwrap();
    std::fs::remove_file(paper.path().join("results/exp5.json")).unwrap();
    let ecnp = || Command::new(env!("CARGO_BIN_EXE_ecnp"));
    let page = smoke.path().join("page");
    let out = ecnp()
        .args(["report", "--results"])
        .arg(smoke.path())
        .arg("--results")
        .arg(paper.path())
        .arg("--out")
        .arg(&page)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(page.join("index.html")).unwrap();
    assert!(
        html.contains("<b>Verdicts at the paper preset, of the ")
            && html.contains("<b>Verdicts at the smoke preset, of the ")
    );
    // Exp 1's +41 pp gap is judged at the paper preset (its result is there) and at smoke.
    assert_eq!(
        html.matches("<td>+41.0 pp [38.7, 43.3]</td><td class=\"holds\">reproduced</td>")
            .count(),
        2,
        "one verdict per preset"
    );
    let md = smoke.path().join("claims.md");
    let out = ecnp()
        .args([
            "tables",
            "--only",
            "claims",
            "--heading",
            "Claims",
            "--results",
        ])
        .arg(smoke.path())
        .arg("--results")
        .arg(paper.path())
        .arg("--markdown")
        .arg(&md)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(
        text.contains(&format!(
            "`ecnp tables --results {} --results {} --only claims`",
            smoke.path().display(),
            paper.path().display()
        )),
        "{text}"
    );
    assert!(
        text.contains("Claims side by side")
            && text.contains("verdict, paper")
            && text.contains("— smoke preset")
    );
    // A folder without results is named, and nothing is written.
    let missing = smoke.path().join("no-such-run");
    let md2 = smoke.path().join("claims2.md");
    let out = ecnp()
        .args(["tables", "--results"])
        .arg(smoke.path())
        .arg("--results")
        .arg(&missing)
        .arg("--markdown")
        .arg(&md2)
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no-such-run"));
    assert!(!md2.exists());
}

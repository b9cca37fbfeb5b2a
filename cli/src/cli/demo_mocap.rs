//! The demo report's real-mocap cases: the suite of `viswarp_engine::scenarios::mocap`
//! (third-party rigs, CMU clips, occluders on the line of sight) played in process by
//! the engine this binary embeds — unwarped, with the paper's controller and with
//! viswarp's — as an HTML section with one feature plot per scenario.
//!
//! Enters: the report directory and `../shared/data` (located as the suite does).
//! Leaves: `mocap/<id>.png` per scenario and the section's HTML, or `None` (with the
//! reason printed) when the shared data is not on this machine.
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use viswarp_engine::scenarios::mocap::{
    self, percent as pct, MocapAssets, MocapRun, SharedData, RATE_HZ,
};
use viswarp_engine::session::Mode;

use super::output::Curves;
use super::plot::plot_png;

/// Plays every mocap scenario and writes its plot; the HTML section.
pub fn section(out: &Path, esc: fn(&str) -> String) -> Result<Option<String>> {
    let data = SharedData::locate(None);
    if !data.present() {
        println!(
            "skipping the real-mocap cases: {} lacks the suite's files",
            data.dir.display()
        );
        return Ok(None);
    }
    let assets = MocapAssets::load(&data).context("loading the mocap suite's assets")?;
    let dir = out.join("mocap");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut rows = String::new();
    let mut figures = String::new();
    for s in mocap::all() {
        let setup = s
            .setup(&assets)
            .with_context(|| format!("setting up {}", s.id))?;
        let runs: Vec<MocapRun> = [Mode::None, Mode::Paper, Mode::Viswarp]
            .iter()
            .map(|&m| s.run(&setup, m))
            .collect::<viswarp_engine::error::Result<_>>()
            .with_context(|| format!("playing {}", s.id))?;
        let (paper, ours) = (runs[1].metrics(), runs[2].metrics());
        let n = mocap::CONTROL_FRAMES;
        let time_s: Vec<f64> = (0..n).map(|f| f as f64 / RATE_HZ as f64).collect();
        let curves = [
            Curves {
                name: format!("{} — viswarp", s.feature_label()),
                time_s: time_s.clone(),
                unwarped: runs[0].warped[..n].to_vec(),
                warped: runs[2].warped[..n].to_vec(),
                target: runs[0].requested[..n].to_vec(),
            },
            Curves {
                name: format!("{} — the paper's controller", s.feature_label()),
                time_s,
                unwarped: runs[0].warped[..n].to_vec(),
                warped: runs[1].warped[..n].to_vec(),
                target: runs[0].requested[..n].to_vec(),
            },
        ];
        let (png, _) = plot_png(s.id, &curves, "requested", 900)?;
        let file = format!("mocap/{}.png", s.id);
        std::fs::write(out.join(&file), png).with_context(|| format!("writing {file}"))?;
        println!(
            "{:<34} closure paper {:>5} → viswarp {:>5}",
            s.id,
            pct(paper.closure_from_frame_10),
            pct(ours.closure_from_frame_10)
        );
        let _ = writeln!(
            rows,
            "<tr><td><a href=\"#{id}\">{id}</a></td><td>{}</td><td>{}</td><td>{} of {}</td><td class=n>{}</td><td class=n>{}</td><td class=n>{}</td><td class=n>{:.2}</td></tr>",
            esc(&s.view_label()),
            esc(s.occluder.label()),
            esc(&s.goal.label()),
            esc(&setup.parts.join("+")),
            pct(paper.closure_from_frame_10),
            pct(ours.closure_from_frame_10),
            pct(ours.wrong_direction_rate),
            ours.release_ratio,
            id = esc(s.id),
        );
        let _ = writeln!(
            figures,
            "<figure id=\"{id}\"><img src=\"{file}\" alt=\"{id}: requested, unwarped and warped\"><figcaption>{id}: clip {} from {:.2} s, {} arm</figcaption></figure>",
            esc(&setup.clip),
            setup.start_s,
            if setup.side == viswarp_engine::rig::roles::Side::Left { "left" } else { "right" },
            id = esc(s.id),
        );
    }
    let mut h = String::new();
    h.push_str("<section><h2>Real motion capture</h2>\n<p>The real-mocap suite (<code>viswarp-scenarios --suite mocap</code>), played in process by the engine this binary embeds, with default controller parameters: the built-in character and CesiumMan on CMU 13_26 and 131_01 retargeted by role, RobotExpressive on its own clips, observers at an angle, occluders written as GLB on the line of sight to the moving arm. Closure: mean over frames 10..60 of (warped − unwarped) / (requested − unwarped); wrong direction: frames ≥ 1 px on the wrong side of unwarped; release: max |ω| 45 frames after the targets return to ×1, over the peak.</p>\n");
    h.push_str("<table><tr><th>scenario</th><th>character · clip · observer</th><th>occluder</th><th>goal</th><th>closure paper</th><th>closure viswarp</th><th>wrong dir. viswarp</th><th>release viswarp</th></tr>\n");
    h.push_str(&rows);
    h.push_str("</table>\n");
    h.push_str(&figures);
    h.push_str("</section>\n");
    Ok(Some(h))
}

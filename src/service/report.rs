//! The HTML report of a job: its summary, then per grasp a thumbnail (the four views, as an
//! inline PNG so the page needs no second request and no credentials for images), the
//! verdict, the trial table and the contact set's metrics. One self-contained page: inline
//! CSS, no scripts, no external fonts or images (the icon is an empty data URL, so the
//! browser asks for no favicon); every value from a client is escaped.

use std::fmt::Write as _;

use serde_json::Value;

use crate::jobs::ShownGrasp;
use crate::store::JobRow;

/// Most grasps a report draws thumbnails for (the rest are listed without one): each is a
/// render, and the page carries them inline.
pub const MAX_REPORT_THUMBNAILS: usize = 64;

/// Side of each view in a report thumbnail (pixels).
pub const REPORT_TILE_PX: u32 = 96;

/// `text` with HTML's special characters escaped (for element text and quoted attributes).
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A number to `digits` significant places, or `–` when absent or not finite.
fn number(value: Option<f64>, digits: usize) -> String {
    match value {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "–".to_owned(),
    }
}

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;color:#222}\
table{border-collapse:collapse;margin:.4em 0}td,th{border:1px solid #ccc;padding:2px 6px;\
text-align:right;font-size:90%}th{background:#f0f0f0}td.l,th.l{text-align:left}\
.grasp{display:flex;gap:1em;align-items:flex-start;border-top:1px solid #ddd;padding:.8em 0}\
.held{color:#176317;font-weight:bold}.failed{color:#a01616;font-weight:bold}\
img{image-rendering:auto;border:1px solid #ccc}";

/// The page of `job` (its row) with result `document` and its grasps; `thumbnails[k]` is
/// grasp k's PNG (none past [`MAX_REPORT_THUMBNAILS`] or where it could not be drawn, with
/// the reason).
pub fn job_report_html(
    job: &JobRow,
    document: &Value,
    grasps: &[ShownGrasp],
    thumbnails: &[std::result::Result<Vec<u8>, String>],
) -> String {
    use base64::Engine as _;
    let mut page = String::new();
    let title = format!("holdfast job {}", job.id);
    let _ = write!(
        page,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>{}</title><link rel=\"icon\" href=\"data:,\"><style>{STYLE}</style></head>\
         <body><h1>{}</h1>",
        escape(&title),
        escape(&title)
    );
    // The job's summary.
    let protocol = document
        .pointer("/protocol")
        .or_else(|| document.pointer("/validation/protocol"));
    let protocol_name = protocol.map(|p| {
        format!(
            "{}/v{}",
            p["name"].as_str().unwrap_or("?"),
            p["version"].as_u64().unwrap_or(0)
        )
    });
    let validated: Vec<&ShownGrasp> = grasps.iter().filter(|g| g.success.is_some()).collect();
    let held = validated.iter().filter(|g| g.success == Some(true)).count();
    let _ = write!(
        page,
        "<table id=\"summary\"><tr><th class=\"l\">kind</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">hand</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">object</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">status</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">grasps</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">validated</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">held</th><td class=\"l\">{held} ({})</td></tr>\
         <tr><th class=\"l\">protocol</th><td class=\"l\">{}</td></tr>\
         <tr><th class=\"l\">run time</th><td class=\"l\">{} s</td></tr></table>",
        escape(&job.kind),
        escape(&job.hand),
        escape(&job.object),
        escape(&job.status),
        grasps.len(),
        validated.len(),
        if validated.is_empty() {
            "not validated".to_owned()
        } else {
            format!("{:.1} %", 100.0 * held as f64 / validated.len() as f64)
        },
        escape(protocol_name.as_deref().unwrap_or("–")),
        number(
            job.finished_at
                .zip(job.started_at)
                .map(|(end, start)| end - start),
            1
        ),
    );
    for (k, shown) in grasps.iter().enumerate() {
        let _ = write!(page, "<div class=\"grasp\" id=\"grasp-{k}\"><div>");
        match thumbnails.get(k) {
            Some(Ok(png)) => {
                let _ = write!(
                    page,
                    "<img class=\"thumbnail\" alt=\"grasp {k}: front, side, top and approach \
                     views\" src=\"data:image/png;base64,{}\">",
                    base64::engine::general_purpose::STANDARD.encode(png),
                );
            }
            Some(Err(reason)) => {
                let _ = write!(page, "<p>no picture: {}</p>", escape(reason));
            }
            None => page.push_str("<p>no picture (past the report's thumbnails)</p>"),
        }
        let _ = write!(page, "</div><div><h2>grasp {k}</h2>");
        let verdict = match (shown.success, &shown.result) {
            (Some(true), _) => "<p class=\"verdict held\">held</p>".to_owned(),
            (Some(false), Some(result)) => format!(
                "<p class=\"verdict failed\">failed: {} ({})</p>",
                result.failure_reason.map_or("unknown", |r| r.as_str()),
                result.failed_trial.map_or("–", |p| p.as_str()),
            ),
            (Some(false), None) => "<p class=\"verdict failed\">failed</p>".to_owned(),
            (None, _) if shown.grasp.passed_filter == Some(false) => {
                "<p class=\"verdict\">not validated: it did not pass the synthesis filter</p>"
                    .to_owned()
            }
            (None, _) => "<p class=\"verdict\">not validated</p>".to_owned(),
        };
        page.push_str(&verdict);
        if let Some(result) = &shown.result {
            if !result.trials.is_empty() {
                page.push_str(
                    "<table class=\"trials\"><tr><th class=\"l\">trial</th><th>held</th>\
                     <th>displacement (mm)</th><th>rotation (°)</th><th>steps</th></tr>",
                );
                for trial in &result.trials {
                    let _ = write!(
                        page,
                        "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td>\
                         <td>{}</td></tr>",
                        trial.direction.as_str(),
                        if trial.held { "yes" } else { "no" },
                        number(Some(1000.0 * trial.displacement_m), 2),
                        number(Some(trial.rotation_deg), 2),
                        trial.steps
                    );
                }
                page.push_str("</table>");
            }
            if let Some(metrics) = &result.metrics {
                let _ = write!(
                    page,
                    "<table class=\"metrics\"><tr><th>contacts</th><th>force closure</th>\
                     <th>margin</th><th>ε (Q1)</th><th>least μ</th>\
                     <th>squeeze imbalance</th></tr><tr><td>{}</td><td>{}</td><td>{}</td>\
                     <td>{}</td><td>{}</td><td>{}</td></tr></table>",
                    result.contacts.len(),
                    if metrics.force_closure { "yes" } else { "no" },
                    number(Some(metrics.margin), 4),
                    number(Some(metrics.epsilon_q1), 4),
                    number(metrics.min_friction, 3),
                    number(result.squeeze_imbalance, 3),
                );
            }
        }
        if let Some(energy) = shown.grasp.energy.get("total") {
            let _ = write!(page, "<p>energy {}</p>", number(Some(*energy), 4));
        }
        page.push_str("</div></div>");
    }
    page.push_str("</body></html>\n");
    page
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_leaves_no_markup() {
        let hostile = "<script>alert('x')</script>&\"";
        let escaped = escape(hostile);
        assert!(!escaped.contains('<') && !escaped.contains('>') && !escaped.contains('"'));
        assert_eq!(
            escaped,
            "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;&amp;&quot;"
        );
    }
}

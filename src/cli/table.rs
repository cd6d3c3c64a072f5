//! `--format table`: the summary a person at a terminal reads, drawn from the same JSON
//! document the command writes for machines (so the two never disagree).

use std::fmt::Write;

use serde_json::Value;

/// How a command prints its result on stdout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum OutputFormat {
    /// The JSON document (the default, for machines).
    #[default]
    Json,
    /// A readable summary; with `--out`, the JSON document still goes to the file.
    Table,
}

/// `held/validated (rate %)` of two counts.
fn held_of(held: u64, validated: u64) -> String {
    if validated == 0 {
        format!("{held}/0")
    } else {
        format!(
            "{held}/{validated} ({:.0} %)",
            100.0 * held as f64 / validated as f64
        )
    }
}

/// `key n, key n` of a JSON object of counts, or `-` when empty.
fn counts(map: &Value) -> String {
    let entries: Vec<String> = map
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| format!("{k} {}", v.as_u64().unwrap_or(0)))
        .collect();
    if entries.is_empty() {
        "-".to_string()
    } else {
        entries.join(", ")
    }
}

/// Left-aligned columns separated by two spaces, the first row a header underlined by dashes.
fn columns(rows: &[Vec<String>]) -> String {
    let widths: Vec<usize> = (0..rows.first().map_or(0, Vec::len))
        .map(|c| {
            rows.iter()
                .map(|r| r.get(c).map_or(0, |s| s.chars().count()))
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for (i, row) in rows.iter().enumerate() {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(cell, w)| format!("{cell:<w$}"))
            .collect();
        let _ = writeln!(out, "{}", line.join("  ").trim_end());
        if i == 0 {
            let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
            let _ = writeln!(out, "{}", rule.join("  "));
        }
    }
    out
}

/// The `holdfast bench` report as tables: per protocol, held over filter-passing validated
/// grasps per hand and object with each hand's total and its failures by phase; then held
/// grasps per second and the synthesis pass counts.
pub fn bench(doc: &Value) -> String {
    let cases = doc["cases"].as_array().cloned().unwrap_or_default();
    let mut hands: Vec<String> = Vec::new();
    let mut objects: Vec<String> = Vec::new();
    for case in &cases {
        for (list, key) in [(&mut hands, "hand"), (&mut objects, "object")] {
            let name = case[key].as_str().unwrap_or_default().to_string();
            if !list.contains(&name) {
                list.push(name);
            }
        }
    }
    let case_of = |hand: &str, object: &str| {
        cases
            .iter()
            .find(|c| c["hand"] == hand && c["object"] == object)
    };
    let header = |last: &[&str]| {
        let mut row = vec!["hand".to_string()];
        row.extend(objects.iter().cloned());
        row.extend(last.iter().map(|s| s.to_string()));
        row
    };
    let mut out = String::new();
    let protocols: Vec<String> = doc["settings"]["protocols"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| p.as_str().map(str::to_string))
        .collect();
    let _ = writeln!(
        out,
        "bench: {} grasps per case, seed {}, {:.1} s\n",
        doc["settings"]["count"],
        doc["settings"]["seed"],
        doc["seconds"].as_f64().unwrap_or(0.0)
    );
    for protocol in &protocols {
        let _ = writeln!(out, "{protocol}: held / filter-passing grasps validated");
        let mut rows = vec![header(&["all", "failures by phase"])];
        for hand in &hands {
            let mut row = vec![hand.clone()];
            let (mut held, mut validated) = (0, 0);
            let mut phases = serde_json::Map::new();
            for object in &objects {
                let v = case_of(hand, object).map(|c| &c["validation_by_protocol"][protocol]);
                match v.filter(|v| v.is_object()) {
                    Some(v) => {
                        let (h, n) = (
                            v["succeeded"].as_u64().unwrap_or(0),
                            v["validated"].as_u64().unwrap_or(0),
                        );
                        held += h;
                        validated += n;
                        row.push(held_of(h, n));
                        for (phase, count) in v["failure_phases"].as_object().into_iter().flatten()
                        {
                            let total = phases.get(phase).and_then(Value::as_u64).unwrap_or(0)
                                + count.as_u64().unwrap_or(0);
                            phases.insert(phase.clone(), total.into());
                        }
                    }
                    None => row.push("error".into()),
                }
            }
            row.push(held_of(held, validated));
            row.push(counts(&Value::Object(phases)));
            rows.push(row);
        }
        let _ = writeln!(out, "{}", columns(&rows));
    }
    if let Some(first) = protocols.first() {
        let _ = writeln!(
            out,
            "held grasps per second (synthesis + {first} validation wall time)"
        );
        let mut rows = vec![header(&[])];
        for hand in &hands {
            let mut row = vec![hand.clone()];
            for object in &objects {
                row.push(case_of(hand, object).map_or("-".into(), |c| {
                    let seconds = c["synthesis"]["seconds"].as_f64().unwrap_or(0.0)
                        + c["validation"]["seconds"].as_f64().unwrap_or(0.0);
                    let held = c["validation"]["succeeded"].as_f64().unwrap_or(0.0);
                    format!("{:.2}", held / seconds.max(1e-9))
                }));
            }
            rows.push(row);
        }
        let _ = writeln!(out, "{}", columns(&rows));
    }
    let _ = writeln!(out, "synthesis: passed the filter / requested");
    let mut rows = vec![header(&[])];
    for hand in &hands {
        let mut row = vec![hand.clone()];
        for object in &objects {
            row.push(case_of(hand, object).map_or("-".into(), |c| {
                if c.get("error").is_some() {
                    "error".into()
                } else {
                    format!(
                        "{}/{}",
                        c["synthesis"]["passed_filter"], c["synthesis"]["requested"]
                    )
                }
            }));
        }
        rows.push(row);
    }
    out.push_str(&columns(&rows));
    for case in cases.iter().filter(|c| c.get("error").is_some()) {
        let _ = writeln!(
            out,
            "error in {}/{}: {}",
            case["hand"].as_str().unwrap_or_default(),
            case["object"].as_str().unwrap_or_default(),
            case["error"]["message"].as_str().unwrap_or_default()
        );
    }
    out
}

/// A validation document (`holdfast validate`, or the `validation` of `synthesize
/// --validate`) as a summary and one line per grasp.
pub fn validation(doc: &Value) -> String {
    let summary = &doc["summary"];
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}/v{}: {} of {} grasps held ({:.0} %)",
        doc["protocol"]["name"].as_str().unwrap_or("?"),
        doc["protocol"]["version"],
        doc["results"]
            .as_array()
            .map_or(0, |r| r.iter().filter(|g| g["success"] == true).count()),
        summary["count"],
        100.0 * summary["success_rate"].as_f64().unwrap_or(0.0)
    );
    let _ = writeln!(
        out,
        "failures by reason: {}; by phase: {}",
        counts(&summary["failure_reasons"]),
        counts(&summary["failure_phases"])
    );
    let directions: Vec<String> = summary["per_direction_hold_rate"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(d, r)| format!("{d} {:.0} %", 100.0 * r.as_f64().unwrap_or(0.0)))
        .collect();
    if !directions.is_empty() {
        let _ = writeln!(out, "held per direction: {}", directions.join(", "));
    }
    let _ = writeln!(out);
    let mut rows = vec![
        ["grasp", "held", "failure", "phase", "contacts", "margin"]
            .map(String::from)
            .to_vec(),
    ];
    for (i, result) in doc["results"].as_array().into_iter().flatten().enumerate() {
        rows.push(vec![
            i.to_string(),
            if result["success"] == true {
                "yes"
            } else {
                "no"
            }
            .into(),
            result["failure_reason"].as_str().unwrap_or("").into(),
            result["failed_trial"].as_str().unwrap_or("").into(),
            result["contacts"]
                .as_array()
                .map_or(0, Vec::len)
                .to_string(),
            result["metrics"]["margin"]
                .as_f64()
                .map_or(String::new(), |m| format!("{m:.3}")),
        ]);
    }
    out.push_str(&columns(&rows));
    out
}

/// A synthesis document (`holdfast synthesize`) as its statistics and one line per grasp;
/// with `--validate`, the validation after it.
pub fn synthesis(doc: &Value) -> String {
    if doc.get("target").is_some() {
        return format!(
            "held target: {} of {} grasps held after {} attempts in {} rounds ({:.0} % of \
             those validated)\n",
            doc["held"],
            doc["count"],
            doc["attempts"],
            doc["rounds"].as_array().map_or(0, Vec::len),
            100.0 * doc["success_rate"].as_f64().unwrap_or(0.0)
        );
    }
    let (synthesis, validation) = match doc.get("synthesis") {
        Some(s) => (s, doc.get("validation")),
        None => (doc, None),
    };
    let stats = &synthesis["stats"];
    let mut out = String::new();
    let _ = writeln!(
        out,
        "synthesis: {} of {} grasps passed the filter\n",
        stats["passed_filter"], stats["requested"],
    );
    let mut rows = vec![
        [
            "grasp",
            "passed",
            "energy",
            "force closure",
            "squeeze margin",
        ]
        .map(String::from)
        .to_vec(),
    ];
    let metrics = synthesis["metrics"].as_array().cloned().unwrap_or_default();
    for (i, grasp) in synthesis["grasps"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        let m = metrics.get(i).cloned().unwrap_or(Value::Null);
        let number = |v: &Value| v.as_f64().map_or(String::new(), |x| format!("{x:.3}"));
        rows.push(vec![
            i.to_string(),
            if grasp["passed_filter"] == true {
                "yes"
            } else {
                "no"
            }
            .into(),
            number(&grasp["energy"]["total"]),
            number(&m["force_closure"]),
            number(&m["squeeze_margin"]),
        ]);
    }
    out.push_str(&columns(&rows));
    if let Some(validation) = validation {
        let _ = writeln!(out);
        out.push_str(&self::validation(validation));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn bench_tables_sum_each_hand_over_its_objects() {
        let case = |hand: &str, object: &str, held: u64, validated: u64| {
            json!({"hand": hand, "object": object,
                "synthesis": {"passed_filter": validated, "requested": 4, "seconds": 1.0},
                "validation": {"succeeded": held, "validated": validated, "seconds": 1.0},
                "validation_by_protocol": {"six_axis_gravity/v9": {"succeeded": held,
                    "validated": validated, "failure_phases": {"trials": validated - held}}}})
        };
        let doc = json!({"settings": {"count": 4, "seed": 0, "protocols": ["six_axis_gravity/v9"]},
            "seconds": 4.0,
            "cases": [case("jaw", "box", 3, 4), case("jaw", "sphere", 1, 2)]});
        let text = bench(&doc);
        assert!(text.contains("3/4 (75 %)"), "{text}");
        assert!(text.contains("4/6 (67 %)"), "{text}");
        assert!(text.contains("trials 2"), "{text}");
        // 3 held in 2 s, 1 held in 2 s.
        assert!(text.contains("1.50") && text.contains("0.50"), "{text}");
    }

    #[test]
    fn columns_align_under_the_header() {
        let text = columns(&[
            vec!["a".into(), "bb".into()],
            vec!["long".into(), "c".into()],
        ]);
        assert_eq!(text, "a     bb\n----  --\nlong  c\n");
    }
}

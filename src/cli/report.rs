//! `eval`'s table, JSON and CSV.

use super::stdout_failed;
use fdscs::eval::{CheckedScores, Counts, DENSITIES, Scores, Sparsification};

/// The columns of a result row: (header, value) pairs; `None` prints as empty / null,
/// as does every score of a set with no pixel of truth (not a perfect 0).
fn eval_columns(s: &Scores, ms: f64) -> Vec<(&'static str, Option<f64>)> {
    let some = |c: &Counts| (c.pixels > 0).then_some(*c);
    let (all, noc) = (some(&s.all), s.noc.as_ref().and_then(some));
    let (all, noc) = (all.as_ref(), noc.as_ref());
    vec![
        ("pixels", Some(s.all.pixels as f64)),
        ("epe", all.map(|c| c.epe())),
        ("out_all_2", all.map(|c| c.out(2))),
        ("out_all_3", all.map(|c| c.out(3))),
        ("out_all_4", all.map(|c| c.out(4))),
        ("out_all_5", all.map(|c| c.out(5))),
        ("epe_noc", noc.map(|c| c.epe())),
        ("out_noc_2", noc.map(|c| c.out(2))),
        ("out_noc_3", noc.map(|c| c.out(3))),
        ("out_noc_4", noc.map(|c| c.out(4))),
        ("out_noc_5", noc.map(|c| c.out(5))),
        ("d1_all", all.map(|c| c.d1())),
        ("d1_noc", noc.map(|c| c.d1())),
        ("d1_bg", s.bg.as_ref().and_then(some).map(|c| c.d1())),
        ("d1_fg", s.fg.as_ref().and_then(some).map(|c| c.d1())),
        ("ms", Some(ms)),
    ]
}

pub fn print_eval_table(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64) {
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    out!(
        "{:<34} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8}",
        "sample",
        "pixels",
        "EPE",
        ">2px",
        ">3px",
        ">3 noc",
        "D1-all",
        "D1-noc",
        "D1-bg",
        "D1-fg",
        "ms"
    );
    let line = |name: &str, s: &Scores, ms: f64| {
        let c: Vec<Option<f64>> = eval_columns(s, ms).into_iter().map(|c| c.1).collect();
        out!(
            "{name:<34} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8.1}",
            s.all.pixels,
            cell(c[1]),
            cell(c[2]),
            cell(c[3]),
            cell(c[8]),
            cell(c[11]),
            cell(c[12]),
            cell(c[13]),
            cell(c[14]),
            ms
        );
    };
    for (name, s, ms) in rows {
        line(name, s, *ms);
    }
    line("all (pixel-pooled)", total, mean_ms);
}

/// `extra`: more fields of the top object (`,"key":value…`, from [`extra_json`]).
pub fn eval_json(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64, extra: &str) -> String {
    let object = |name: &str, s: &Scores, ms: f64| {
        let fields: Vec<String> = eval_columns(s, ms)
            .into_iter()
            .map(|(k, v)| format!("\"{k}\":{}", v.map_or("null".into(), |v| format!("{v}"))))
            .collect();
        format!("{{\"name\":{:?},{}}}", name, fields.join(","))
    };
    let samples: Vec<String> = rows.iter().map(|(n, s, ms)| object(n, s, *ms)).collect();
    format!("{{\"samples\":[{}],\"overall\":{}{extra}}}\n", samples.join(","), object("all", total, mean_ms))
}

pub fn eval_csv(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64) -> String {
    let header: Vec<&str> = eval_columns(total, 0.0).into_iter().map(|c| c.0).collect();
    let mut out = format!("name,{}\n", header.join(","));
    let mut line = |name: &str, s: &Scores, ms: f64| {
        let cells: Vec<String> =
            eval_columns(s, ms).into_iter().map(|(_, v)| v.map_or(String::new(), |v| format!("{v}"))).collect();
        out.push_str(&format!("{},{}\n", name.replace(',', ";"), cells.join(",")));
    };
    for (n, s, ms) in rows {
        line(n, s, *ms);
    }
    line("all", total, mean_ms);
    out
}

/// `eval --confidence`: the pooled sparsification curve beside the oracle's, and their areas.
pub fn print_sparsification(s: &Sparsification) {
    out!("\nconfidence: the most confident share of each image's pixels with truth (pooled)");
    out!("{:>8} {:>9} {:>9} {:>9} {:>9} {:>11}", "density", "D1 %", "EPE px", "oracle D1", "oracle EPE", "D1 / D1@100");
    for (k, d) in DENSITIES.iter().enumerate() {
        let (c, o) = (&s.by_confidence[k], &s.oracle[k]);
        out!(
            "{:>7.0}% {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>11.3}",
            100.0 * d,
            c.d1(),
            c.epe(),
            o.d1(),
            o.epe(),
            s.d1_ratio(k)
        );
    }
    let (area, oracle) = s.d1_areas();
    out!("area under the D1 curve (50-100 %): {area:.4}, oracle {oracle:.4}, ratio {:.2}", area / oracle.max(1e-12));
}

/// `eval --lr-check`: what the check keeps and how good that is.
pub fn print_lr_check(c: &CheckedScores) {
    out!(
        "\nleft-right check: keeps {:.2}% of the pixels with truth; D1 of the kept {:.3}% (all, without the check: {:.3}%), ratio {:.3}",
        100.0 * c.density(),
        c.kept.d1(),
        c.plain.d1(),
        c.kept.d1() / c.plain.d1().max(1e-12)
    );
}

/// The JSON fields `eval --confidence` / `--lr-check` add to `--json`'s object.
pub fn extra_json(s: Option<&Sparsification>, c: Option<&CheckedScores>) -> String {
    let mut fields = Vec::new();
    if let Some(s) = s {
        let curve = |counts: &[fdscs::eval::Counts]| {
            let points: Vec<String> = DENSITIES
                .iter()
                .zip(counts)
                .map(|(d, c)| format!("{{\"density\":{d},\"d1\":{},\"epe\":{}}}", c.d1(), c.epe()))
                .collect();
            format!("[{}]", points.join(","))
        };
        let (area, oracle) = s.d1_areas();
        fields.push(format!(
            "\"sparsification\":{{\"confidence\":{},\"oracle\":{},\"d1_area\":{area},\"oracle_d1_area\":{oracle},\"d1_ratio_at_90\":{}}}",
            curve(&s.by_confidence),
            curve(&s.oracle),
            s.d1_ratio(2)
        ));
    }
    if let Some(c) = c {
        fields.push(format!(
            "\"lr_check\":{{\"density\":{},\"d1_kept\":{},\"d1_all\":{}}}",
            c.density(),
            c.kept.d1(),
            c.plain.d1()
        ));
    }
    fields.iter().map(|f| format!(",{f}")).collect()
}

//! The Middlebury-style ranking: one column per dataset, each row ranked per
//! column, rows ordered by their average rank. Pure: rows and metric in,
//! table out.
//!
//! Ranks are competition ranks (equal values share a rank, the next rank skips:
//! 1, 2, 2, 4). A row without a value in a column (a submission made before
//! the dataset joined the suite) ranks below every row that has one; a row
//! without any value of the metric (the initial estimate's time) is not
//! ranked by it. Columns
//! where the metric is undefined for every row (MSE on a dataset without
//! ground truth) are not ranked. The ground-truth row is shown as the
//! reference line, not ranked.
//!
//! Robustness suites (the paper's section VI) have one more table,
//! [`robustness`]: per entry, the fraction of each noise level's datasets it
//! solved, and the area under that curve, by which the entries are ranked
//! there. The per-dataset ranking does not change.

use std::collections::HashMap;

use serde::Serialize;

use crate::metrics::{Metric, Source, TruthValue};

/// One dataset column.
#[derive(Debug, Clone)]
pub struct Column {
    pub dataset_id: i64,
    pub slug: String,
    pub chi2_truth: Option<f64>,
    pub chi2_optimum: Option<f64>,
}

/// One scored posterior: the stored evaluation.
#[derive(Debug, Clone)]
pub struct Score {
    /// The Evaluation's JSON object.
    pub scores: serde_json::Map<String, serde_json::Value>,
    pub solved: Option<bool>,
    pub seconds: Option<f64>,
    /// The submission's reference seconds (`mapbench solve --reference` on the
    /// suite's first dataset, on the submitter's machine; for a baseline, the
    /// server's Gauss-Newton baseline there).
    pub reference_seconds: Option<f64>,
}

impl Score {
    fn value(&self, metric: &Metric) -> Option<f64> {
        let v = match metric.source {
            Source::Solved => self.solved.map(|s| if s { 1.0 } else { 0.0 }),
            Source::Seconds => self.seconds,
            Source::NormalizedSeconds => match (self.seconds, self.reference_seconds) {
                (Some(s), Some(r)) if r > 0.0 => Some(s / r),
                _ => None,
            },
            Source::Evaluation => self.scores.get(metric.key).and_then(serde_json::Value::as_f64),
        };
        v.filter(|v| v.is_finite())
    }
}

/// One submission with its scores by dataset id.
#[derive(Debug, Clone)]
pub struct Entry {
    pub submission_id: i64,
    pub method: String,
    pub baseline: bool,
    pub scores: HashMap<i64, Score>,
    /// Shown to everybody (a baseline, a published one); else only to its
    /// owner, who is the viewer: then it ranks beside the public rows
    /// without moving them ([`ranks_beside`]).
    pub public: bool,
}

/// A ranked value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Cell {
    pub value: Option<f64>,
    pub rank: Option<usize>,
}

/// One leaderboard row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// `None` for the ground-truth row.
    pub rank: Option<usize>,
    pub method: String,
    pub submission_id: Option<i64>,
    pub baseline: bool,
    pub ground_truth: bool,
    pub average_rank: Option<f64>,
    /// By dataset slug, in column order.
    pub values: Vec<(String, Cell)>,
}

/// The ranked table.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaderboard {
    pub metric: &'static Metric,
    pub columns: Vec<String>,
    pub rows: Vec<Row>,
}

/// The ground truth's own value of a metric, where it is known without
/// revealing anything hidden beyond the public chi2_truth.
fn truth_value(metric: &Metric, c: &Column) -> Option<f64> {
    let truth = c.chi2_truth?;
    match metric.truth {
        TruthValue::Chi2 => Some(truth),
        TruthValue::One => Some(1.0),
        TruthValue::Chi2OverOptimum => c.chi2_optimum.map(|o| truth / o),
        TruthValue::Zero => Some(0.0),
        TruthValue::Unknown => None,
    }
}

/// Values of the server's own making this close (relative) are equal: noise
/// levels, average ranks and robustness areas, which differ by rounding
/// only. A metric's values tie by the metric's own rule ([`Metric::ties`]).
pub const TIE_TOLERANCE: f64 = 1e-9;

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= TIE_TOLERANCE * a.abs().max(b.abs())
}

/// Competition ranks of `values` (None ranks last, with no rank of its own),
/// where `tie` says which neighbours are equal. In order from the best, a
/// value that ties with the one before it joins that one's group: a group is
/// a chain of ties, every member has the rank of its first, and two values
/// that tie always share a rank (printed alike, say), which a rule of "the
/// number strictly better" could break when ties do not chain transitively.
fn ranks(values: &[Option<f64>], lower_is_better: bool, tie: impl Fn(f64, f64) -> bool) -> Vec<Option<usize>> {
    let mut order: Vec<(usize, f64)> = values.iter().enumerate().filter_map(|(i, v)| v.map(|v| (i, v))).collect();
    order.sort_by(|a, b| if lower_is_better { a.1.total_cmp(&b.1) } else { b.1.total_cmp(&a.1) });
    let mut out = vec![None; values.len()];
    let mut group_rank = 1;
    for (k, &(i, v)) in order.iter().enumerate() {
        if k > 0 && !tie(order[k - 1].1, v) {
            group_rank = k + 1;
        }
        out[i] = Some(group_rank);
    }
    out
}

/// [`ranks`] of the public values; each private value (`public[i]` false)
/// gets the rank it would have among the public ones alone, so that an
/// owner's private rows (their own re-runs, say) never renumber the board
/// everybody else sees: beside them, the public rows keep their public ranks.
fn ranks_beside(
    values: &[Option<f64>],
    public: &[bool],
    lower_is_better: bool,
    tie: impl Fn(f64, f64) -> bool + Copy,
) -> Vec<Option<usize>> {
    let shown: Vec<Option<f64>> = values.iter().zip(public).map(|(v, &p)| v.filter(|_| p)).collect();
    let mut out = ranks(&shown, lower_is_better, tie);
    for (i, v) in values.iter().enumerate().filter(|&(i, _)| !public[i]) {
        let mut with = shown.clone();
        with[i] = *v;
        out[i] = ranks(&with, lower_is_better, tie)[i];
    }
    out
}

/// Ranks `entries` on `columns` by `metric`: each dataset a column of its own.
pub fn rank(metric: &'static Metric, columns: &[Column], entries: &[Entry]) -> Leaderboard {
    let groups: Vec<Group> =
        columns.iter().map(|c| Group { name: c.slug.clone(), dataset_ids: vec![c.dataset_id] }).collect();
    rank_groups(metric, &groups, columns, entries)
}

/// The ranked table: `entries` ordered by their average rank (ties by
/// submission id) and ranked by it, each with its `cells` under `columns`,
/// and the ground truth's row last when there is one (`truth`: its value
/// per column).
fn table(
    metric: &'static Metric,
    columns: Vec<String>,
    entries: &[Entry],
    cells: Vec<Vec<Cell>>,
    average: &[Option<f64>],
    truth: Option<Vec<Option<f64>>>,
) -> Leaderboard {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (average[a].unwrap_or(f64::INFINITY), average[b].unwrap_or(f64::INFINITY));
        x.total_cmp(&y).then(entries[a].submission_id.cmp(&entries[b].submission_id))
    });
    let public: Vec<bool> = entries.iter().map(|e| e.public).collect();
    let overall = ranks_beside(average, &public, true, same);
    let mut rows: Vec<Row> = order
        .into_iter()
        .map(|i| Row {
            rank: overall[i],
            method: entries[i].method.clone(),
            submission_id: Some(entries[i].submission_id),
            baseline: entries[i].baseline,
            ground_truth: false,
            average_rank: average[i],
            values: columns.iter().cloned().zip(cells[i].iter().copied()).collect(),
        })
        .collect();
    if let Some(truth) = truth {
        rows.push(Row {
            rank: None,
            method: "Ground truth (reference)".into(),
            submission_id: None,
            baseline: false,
            ground_truth: true,
            average_rank: None,
            values: columns.iter().cloned().zip(truth.into_iter().map(|value| Cell { value, rank: None })).collect(),
        });
    }
    Leaderboard { metric, columns, rows }
}

/// The column of a challenge's table ([`rank_means`]).
pub const MEAN_COLUMN: &str = "mean over instances";

/// Ranks a challenge's `entries`: no two participants share a problem, so
/// each row's value is the mean of `metric` over the instances it has scores
/// for (a participant's own; a baseline's, every participant's), ranked as
/// one column. For "solved" the mean is the fraction solved.
pub fn rank_means(metric: &'static Metric, columns: &[Column], entries: &[Entry]) -> Leaderboard {
    let all: Vec<i64> = columns.iter().map(|c| c.dataset_id).collect();
    rank_groups(metric, &[Group { name: MEAN_COLUMN.to_owned(), dataset_ids: all }], columns, entries)
}

/// A column of datasets ranked together by their mean ([`rank_groups`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub name: String,
    pub dataset_ids: Vec<i64>,
}

/// Ranks `entries` with one column per group of datasets: each row's value
/// there is the mean of `metric` over the group's datasets it has a value
/// for (for "solved", the fraction solved), ranked per column (a missing
/// value after every present one; a column nobody has a value in is not
/// ranked), and the rows by their average rank (a row with no value at all
/// has none). A dataset per group is the Middlebury table ([`rank`]); a
/// robustness suite of a thousand problems is read a noise level per group.
pub fn rank_groups(metric: &'static Metric, groups: &[Group], columns: &[Column], entries: &[Entry]) -> Leaderboard {
    fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
        let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        (n > 0).then(|| sum / n as f64)
    }
    let public: Vec<bool> = entries.iter().map(|e| e.public).collect();
    let n = entries.len();
    let mut cells: Vec<Vec<Cell>> = vec![Vec::with_capacity(groups.len()); n];
    let mut rank_sums = vec![0.0; n];
    let mut ranked_groups = 0usize;
    for g in groups {
        let values: Vec<Option<f64>> =
            entries.iter().map(|e| mean(g.dataset_ids.iter().filter_map(|d| e.scores.get(d)?.value(metric)))).collect();
        let present = values.iter().zip(&public).filter(|(v, p)| v.is_some() && **p).count();
        let rs = ranks_beside(&values, &public, metric.lower_is_better, |a, b| metric.ties(a, b));
        if present > 0 {
            ranked_groups += 1;
        }
        for (i, (v, r)) in values.iter().zip(&rs).enumerate() {
            if present > 0 {
                rank_sums[i] += r.unwrap_or(present + 1) as f64;
            }
            cells[i].push(Cell { value: *v, rank: *r });
        }
    }
    let average: Vec<Option<f64>> = cells
        .iter()
        .zip(&rank_sums)
        .map(|(c, &s)| (ranked_groups > 0 && c.iter().any(|c| c.value.is_some())).then(|| s / ranked_groups as f64))
        .collect();
    let truth = columns.iter().any(|c| c.chi2_truth.is_some()).then(|| {
        groups
            .iter()
            .map(|g| {
                mean(
                    columns
                        .iter()
                        .filter(|c| g.dataset_ids.contains(&c.dataset_id))
                        .filter_map(|c| truth_value(metric, c)),
                )
            })
            .collect()
    });
    table(metric, groups.iter().map(|g| g.name.clone()).collect(), entries, cells, &average, truth)
}

/// The leaderboard as CSV: rank, method, submission_id, baseline,
/// ground_truth, average_rank, then each dataset's value and rank.
///
/// A text cell (a method's name, a dataset's slug) that a spreadsheet would
/// read as a formula (it starts with = + - @, a tab or CR) gets a leading
/// apostrophe, as OWASP advises against CSV injection; numbers are written
/// by this function, never from text, and stay numbers.
pub fn to_csv(board: &Leaderboard) -> String {
    fn field(s: &str) -> String {
        let s = if s.starts_with(['=', '+', '-', '@', '\t', '\r']) { format!("'{s}") } else { s.to_owned() };
        if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s }
    }
    fn opt<T: ToString>(v: Option<T>) -> String {
        v.map(|v| v.to_string()).unwrap_or_default()
    }
    let mut out = String::from("rank,method,submission_id,baseline,ground_truth,average_rank");
    for c in &board.columns {
        out.push_str(&format!(",{},{}", field(c), field(&format!("{c}_rank"))));
    }
    out.push('\n');
    for r in &board.rows {
        out.push_str(&format!(
            "{},{},{},{},{},{}",
            opt(r.rank),
            field(&r.method),
            opt(r.submission_id),
            r.baseline,
            r.ground_truth,
            opt(r.average_rank)
        ));
        for (_, cell) in &r.values {
            out.push_str(&format!(",{},{}", opt(cell.value), opt(cell.rank)));
        }
        out.push('\n');
    }
    out
}

// ---- robustness ----

/// One noise level of a robustness suite and its datasets.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Level {
    pub noise_level: f64,
    pub dataset_ids: Vec<i64>,
}

/// An entry's robustness curve.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Curve {
    pub submission_id: i64,
    pub method: String,
    pub baseline: bool,
    /// Competition rank by AUC (higher is better); `None` without levels.
    pub rank: Option<usize>,
    /// Per level: how many of its datasets were solved.
    pub solved: Vec<usize>,
    /// Per level: the fraction of its datasets solved, 0 to 1.
    pub fractions: Vec<f64>,
    /// Per level: the 95% Wilson score interval of that fraction (a binomial
    /// interval: two curves whose intervals do not overlap differ).
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// The area under the curve, normalised by the noise range (1: everything solved).
    pub auc: Option<f64>,
}

/// A robustness suite's curves, best AUC first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Robustness {
    pub levels: Vec<Level>,
    pub curves: Vec<Curve>,
}

/// The distinct noise levels of `datasets` ((dataset id, noise level) pairs),
/// ascending; levels equal within [`TIE_TOLERANCE`] are one. Datasets without
/// a (finite) noise level are left out.
pub fn noise_levels(datasets: &[(i64, Option<f64>)]) -> Vec<Level> {
    let mut noisy: Vec<(i64, f64)> =
        datasets.iter().filter_map(|&(id, n)| n.filter(|n| n.is_finite()).map(|n| (id, n))).collect();
    noisy.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let mut levels: Vec<Level> = Vec::new();
    for (id, n) in noisy {
        match levels.last_mut() {
            Some(l) if same(l.noise_level, n) => l.dataset_ids.push(id),
            _ => levels.push(Level { noise_level: n, dataset_ids: vec![id] }),
        }
    }
    levels
}

/// The normal quantile of a two-sided 95% interval.
const Z95: f64 = 1.959_963_984_540_054;

/// The 95% Wilson score interval of `k` successes in `n` trials: unlike the
/// normal approximation it stays within [0, 1] and is not empty at 0 or n
/// solved. (0, 1) when `n` is 0.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The area under the piecewise-linear curve through (xs, ys) (trapezoids),
/// divided by the x range, so that a curve at 1 everywhere has 1. One point:
/// its y. No point: `None`. `xs` must be ascending.
pub fn auc(xs: &[f64], ys: &[f64]) -> Option<f64> {
    let n = xs.len().min(ys.len());
    match n {
        0 => None,
        1 => Some(ys[0]),
        _ => {
            let range = xs[n - 1] - xs[0];
            if range.is_nan() || range <= 0.0 {
                return Some(ys[..n].iter().sum::<f64>() / n as f64);
            }
            let area: f64 = (1..n).map(|i| (xs[i] - xs[i - 1]) * (ys[i] + ys[i - 1]) / 2.0).sum();
            Some(area / range)
        }
    }
}

/// Every entry's fraction solved per noise level and its AUC, sorted by AUC
/// (best first; equal AUCs by submission id). A dataset an entry has no
/// evaluation of, or whose `solved` is unknown, counts as not solved.
pub fn robustness(datasets: &[(i64, Option<f64>)], entries: &[Entry]) -> Robustness {
    let levels = noise_levels(datasets);
    let xs: Vec<f64> = levels.iter().map(|l| l.noise_level).collect();
    let mut curves: Vec<Curve> = entries
        .iter()
        .map(|e| {
            let solved: Vec<usize> = levels
                .iter()
                .map(|l| l.dataset_ids.iter().filter(|d| e.scores.get(d).and_then(|s| s.solved) == Some(true)).count())
                .collect();
            let fractions: Vec<f64> =
                solved.iter().zip(&levels).map(|(&k, l)| k as f64 / l.dataset_ids.len() as f64).collect();
            let (lower, upper) = solved.iter().zip(&levels).map(|(&k, l)| wilson(k, l.dataset_ids.len())).unzip();
            Curve {
                submission_id: e.submission_id,
                method: e.method.clone(),
                baseline: e.baseline,
                rank: None,
                auc: auc(&xs, &fractions),
                solved,
                fractions,
                lower,
                upper,
            }
        })
        .collect();
    let aucs: Vec<Option<f64>> = curves.iter().map(|c| c.auc).collect();
    for (c, r) in curves.iter_mut().zip(ranks(&aucs, false, same)) {
        c.rank = r;
    }
    curves.sort_by(|a, b| {
        let key = |c: &Curve| c.rank.unwrap_or(usize::MAX);
        key(a).cmp(&key(b)).then(a.submission_id.cmp(&b.submission_id))
    });
    Robustness { levels, curves }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{default_metric, ranked_metric as metric};

    fn col(id: i64, truth: Option<f64>) -> Column {
        Column { dataset_id: id, slug: format!("d{id}"), chi2_truth: truth, chi2_optimum: Some(1.0) }
    }

    fn entry(id: i64, chi2: &[(i64, f64)]) -> Entry {
        let scores = chi2
            .iter()
            .map(|&(d, c)| {
                let mut m = serde_json::Map::new();
                m.insert("chi2".into(), c.into());
                (d, Score { scores: m, solved: Some(c < 2.0), seconds: Some(c), reference_seconds: Some(2.0) })
            })
            .collect();
        Entry { submission_id: id, method: format!("m{id}"), baseline: id > 100, scores, public: true }
    }

    #[test]
    fn ranks_per_column_and_by_average() {
        let cols = [col(1, Some(5.0)), col(2, None)];
        let entries =
            [entry(1, &[(1, 3.0), (2, 9.0)]), entry(2, &[(1, 1.0), (2, 9.0)]), entry(3, &[(1, 2.0), (2, 4.0)])];
        let b = rank(default_metric(), &cols, &entries);
        let ids: Vec<_> = b.rows.iter().map(|r| r.submission_id).collect();
        // averages: m1 (3 + 2) / 2 = 2.5, m2 (1 + 2) / 2 = 1.5, m3 (2 + 1) / 2 = 1.5
        assert_eq!(ids, [Some(2), Some(3), Some(1), None]);
        assert_eq!(b.rows[0].rank, Some(1));
        assert_eq!(b.rows[1].rank, Some(1));
        assert_eq!(b.rows[2].rank, Some(3));
        assert_eq!(b.rows[0].values[1].1, Cell { value: Some(9.0), rank: Some(2) });
        assert_eq!(b.rows[2].values[1].1.rank, Some(2), "ties share a rank");
        let truth = &b.rows[3];
        assert!(truth.ground_truth && truth.rank.is_none());
        assert_eq!(truth.values[0].1.value, Some(5.0));
        assert_eq!(truth.values[1].1.value, None);
    }

    #[test]
    fn a_challenge_ranks_the_mean_over_each_rows_own_instances() {
        // Participants 1 and 2 each have their own two instances; the baseline (101) has all four.
        let cols = [col(1, Some(2.0)), col(2, Some(4.0)), col(3, Some(6.0)), col(4, None)];
        let entries = [
            entry(1, &[(1, 3.0), (2, 5.0)]),
            entry(2, &[(3, 1.0), (4, 1.5)]),
            entry(101, &[(1, 4.0), (2, 4.0), (3, 4.0), (4, 4.0)]),
        ];
        let b = rank_means(default_metric(), &cols, &entries);
        assert_eq!(b.columns, [MEAN_COLUMN]);
        let r: Vec<_> = b.rows.iter().map(|r| (r.submission_id, r.rank, r.values[0].1.value)).collect();
        assert_eq!(
            r,
            [
                (Some(2), Some(1), Some(1.25)),
                (Some(1), Some(2), Some(4.0)),
                (Some(101), Some(2), Some(4.0)),
                (None, None, Some(4.0))
            ]
        );
        let truth = b.rows.last().unwrap();
        assert!(truth.ground_truth);
        assert_eq!(truth.values[0].1.value, Some(4.0), "the mean of the known truths");
        let solved = rank_means(metric("solved").unwrap(), &cols, &entries);
        assert_eq!(solved.rows[0].values[0].1.value, Some(1.0), "participant 2 solved both");
        assert_eq!(solved.rows[1].values[0].1.value, Some(0.0));
    }

    #[test]
    fn values_equal_to_rounding_share_a_rank() {
        let cols = [col(1, None)];
        let entries =
            [entry(1, &[(1, 9035.64931507507)]), entry(2, &[(1, 9035.64931507506)]), entry(3, &[(1, 9036.0)])];
        let b = rank(default_metric(), &cols, &entries);
        let r: Vec<_> = b.rows.iter().map(|r| (r.submission_id, r.rank)).collect();
        assert_eq!(r, [(Some(1), Some(1)), (Some(2), Some(1)), (Some(3), Some(3))]);
    }

    #[test]
    fn a_six_digit_file_at_the_optimum_ties_with_the_optimum() {
        // Three baselines at the optimum and GTSAM's writeG2o file of it
        // (chi2 / chi2_optimum = 1.00000006): all print 438.736, all rank 1.
        let cols = [col(1, None)];
        let opt = 438.73601234;
        let entries = [
            entry(1, &[(1, opt * 1.00000006)]),
            entry(101, &[(1, opt)]),
            entry(102, &[(1, opt * (1.0 + 1e-13))]),
            entry(103, &[(1, opt * (1.0 + 2e-13))]),
            entry(2, &[(1, opt * 1.001)]),
        ];
        let b = rank(default_metric(), &cols, &entries);
        let r: Vec<_> = b.rows.iter().map(|r| (r.submission_id, r.values[0].1.rank)).collect();
        assert_eq!(
            r,
            [(Some(1), Some(1)), (Some(101), Some(1)), (Some(102), Some(1)), (Some(103), Some(1)), (Some(2), Some(5))]
        );
    }

    #[test]
    fn values_printed_alike_share_a_rank_and_ties_chain() {
        // 1.234564 and 1.234565 print alike only with the rounding of the
        // pages (1.23456 and 1.23457 otherwise): one beyond the relative
        // tolerance of seconds still ties by its printed value.
        let seconds = metric("seconds").unwrap();
        assert!(seconds.ties(0.1234561, 0.1234564), "both print 0.123456");
        assert!(!seconds.ties(0.123456, 0.123457));
        // A chain of ties is one group: the third ties the second, which ties
        // the first, so all three rank 1, though the first and third do not tie.
        let chi2 = default_metric();
        let (a, b, c) = (100.0, 100.0008, 100.0016);
        assert!(chi2.ties(a, b) && chi2.ties(b, c) && !chi2.ties(a, c));
        let got = ranks(&[Some(c), Some(a), None, Some(b), Some(101.0)], true, |x, y| chi2.ties(x, y));
        assert_eq!(got, [Some(1), Some(1), None, Some(1), Some(4)]);
        // The MSE against the optimum: 0 (the optimum itself) ties with what
        // 6 digits leave of it, not with a millimetre's more.
        let mse = metric("mse_xy_optimum").unwrap();
        assert!(mse.ties(0.0, 4.5e-8) && !mse.ties(0.0, 2e-6));
    }

    #[test]
    fn private_rows_rank_beside_the_public_ones_without_moving_them() {
        // The owner's two private re-runs (8, 9) are better than everybody:
        // each shows rank 1, and the public rows keep the ranks everybody sees.
        let cols = [col(1, None), col(2, None)];
        let private = |mut e: Entry| {
            e.public = false;
            e
        };
        let entries = [
            entry(1, &[(1, 3.0), (2, 4.0)]),
            entry(2, &[(1, 5.0), (2, 6.0)]),
            private(entry(8, &[(1, 1.0), (2, 1.0)])),
            private(entry(9, &[(1, 1.0), (2, 5.0)])),
        ];
        let b = rank(default_metric(), &cols, &entries);
        let r: Vec<_> = b.rows.iter().map(|r| (r.submission_id, r.rank, r.values[1].1.rank)).collect();
        // Equal average ranks in submission order.
        assert_eq!(
            r,
            [
                (Some(1), Some(1), Some(1)),
                (Some(8), Some(1), Some(1)),
                (Some(9), Some(2), Some(2)),
                (Some(2), Some(2), Some(2))
            ]
        );
        let public = rank(default_metric(), &cols, &entries[..2]);
        let ranks = |b: &Leaderboard, id| b.rows.iter().find(|r| r.submission_id == Some(id)).map(|r| r.rank);
        for id in [1, 2] {
            assert_eq!(ranks(&b, id), ranks(&public, id), "{id}: as everybody else sees it");
        }
    }

    #[test]
    fn higher_is_better_for_solved_and_missing_values_rank_last() {
        let cols = [col(1, None), col(2, None)];
        let entries = [entry(1, &[(1, 1.0), (2, 3.0)]), entry(2, &[(1, 3.0)])];
        let b = rank(metric("solved").unwrap(), &cols, &entries);
        assert_eq!(b.rows[0].submission_id, Some(1));
        assert_eq!(b.rows[0].values[0].1, Cell { value: Some(1.0), rank: Some(1) });
        assert_eq!(b.rows[1].values[1].1, Cell { value: None, rank: None });
        // m2: rank 2 on d1, missing on d2 (ranks after the one present value: 2).
        assert_eq!(b.rows[1].average_rank, Some(2.0));
        assert!(!b.rows.iter().any(|r| r.ground_truth), "no truth, no truth row");
    }

    #[test]
    fn normalised_time_divides_by_the_reference_seconds() {
        let b = rank(metric("normalized_seconds").unwrap(), &[col(1, None)], &[entry(1, &[(1, 3.0)])]);
        assert_eq!(b.rows[0].values[0].1.value, Some(1.5));
    }

    #[test]
    fn a_row_without_any_time_is_not_ranked_by_time() {
        // The initial estimate solves nothing: no seconds, no rank by time,
        // below the rows that have one; still ranked by chi2.
        let cols = [col(1, None), col(2, None)];
        let mut initial = entry(101, &[(1, 9.0), (2, 9.0)]);
        for s in initial.scores.values_mut() {
            s.seconds = None;
        }
        let entries = [initial, entry(1, &[(1, 3.0), (2, 4.0)])];
        for key in ["seconds", "normalized_seconds"] {
            let b = rank(metric(key).unwrap(), &cols, &entries);
            let r: Vec<_> = b.rows.iter().map(|r| (r.submission_id, r.rank, r.average_rank)).collect();
            assert_eq!(r, [(Some(1), Some(1), Some(1.0)), (Some(101), None, None)], "{key}");
        }
        let b = rank(default_metric(), &cols, &entries);
        assert_eq!(b.rows[1].rank, Some(2));
    }

    #[test]
    fn undefined_columns_are_not_ranked() {
        let cols = [col(1, None)];
        let b = rank(metric("mse_xy").unwrap(), &cols, &[entry(1, &[(1, 1.0)])]);
        assert_eq!(b.rows[0].average_rank, None);
        assert_eq!(b.rows[0].values[0].1, Cell { value: None, rank: None });
    }

    #[test]
    fn csv_quotes_what_needs_it() {
        let mut e = entry(1, &[(1, 1.5)]);
        e.method = "a, \"b\"".into();
        let csv = to_csv(&rank(default_metric(), &[col(1, Some(2.0))], &[e]));
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "rank,method,submission_id,baseline,ground_truth,average_rank,d1,d1_rank");
        assert_eq!(lines[1], "1,\"a, \"\"b\"\"\",1,false,false,1,1.5,1");
        assert_eq!(lines[2], ",Ground truth (reference),,false,true,,2,");
    }

    #[test]
    fn csv_text_cells_cannot_be_formulas() {
        let cols = [col(1, None)];
        for (name, written) in [
            ("=cmd|' /C calc'!A0", "'=cmd|' /C calc'!A0"),
            ("+1", "'+1"),
            ("-2+3", "'-2+3"),
            ("@SUM(A1)", "'@SUM(A1)"),
            ("\tx", "'\tx"),
            ("=a,b", "\"'=a,b\""),
            ("a=b", "a=b"),
        ] {
            let mut e = entry(1, &[(1, -1.5)]);
            e.method = name.into();
            let csv = to_csv(&rank(default_metric(), &cols, &[e]));
            let row = csv.lines().nth(1).unwrap().to_owned();
            assert!(row.starts_with(&format!("1,{written},1,")), "{name:?}: {row}");
            assert!(row.ends_with(",-1.5,1"), "numbers stay numbers: {row}");
        }
    }

    fn solved_entry(id: i64, baseline: bool, solved: &[(i64, Option<bool>)]) -> Entry {
        let scores = solved
            .iter()
            .map(|&(d, s)| {
                (d, Score { scores: serde_json::Map::new(), solved: s, seconds: None, reference_seconds: None })
            })
            .collect();
        Entry { submission_id: id, method: format!("m{id}"), baseline, scores, public: true }
    }

    #[test]
    fn noise_levels_group_equal_values_in_order() {
        let ds =
            [(1, Some(0.2)), (2, Some(0.1)), (3, Some(0.1 + 1e-12)), (4, None), (5, Some(f64::NAN)), (6, Some(0.3))];
        let levels = noise_levels(&ds);
        let got: Vec<(f64, Vec<i64>)> = levels.into_iter().map(|l| (l.noise_level, l.dataset_ids)).collect();
        assert_eq!(got, [(0.1, vec![2, 3]), (0.2, vec![1]), (0.3, vec![6])]);
    }

    #[test]
    fn auc_is_the_normalised_trapezoid_area() {
        assert_eq!(auc(&[], &[]), None);
        assert_eq!(auc(&[0.5], &[0.25]), Some(0.25));
        assert_eq!(auc(&[1.0, 2.0, 3.0], &[1.0, 1.0, 1.0]), Some(1.0));
        assert_eq!(auc(&[1.0, 2.0, 3.0], &[0.0, 0.0, 0.0]), Some(0.0));
        // (1 + 0.5) / 2 * 1 + (0.5 + 0) / 2 * 3 = 0.75 + 0.75, over 4.
        assert_eq!(auc(&[0.0, 1.0, 4.0], &[1.0, 0.5, 0.0]), Some(0.375));
    }

    #[test]
    fn robustness_curves_count_solved_datasets_per_level() {
        let ds = [(1, Some(0.1)), (2, Some(0.1)), (3, Some(0.2)), (4, Some(0.2)), (5, Some(0.3)), (6, Some(0.3))];
        let all: Vec<(i64, Option<bool>)> = (1..=6).map(|d| (d, Some(true))).collect();
        let entries = [
            // Half of level 1, nothing after; dataset 2 without an evaluation, 3 unknown.
            solved_entry(7, false, &[(1, Some(true)), (3, None), (4, Some(false))]),
            solved_entry(3, true, &all),
            // Everything but the last level.
            solved_entry(5, false, &[(1, Some(true)), (2, Some(true)), (3, Some(true)), (4, Some(true))]),
            solved_entry(4, true, &all),
        ];
        let r = robustness(&ds, &entries);
        let xs: Vec<f64> = r.levels.iter().map(|l| l.noise_level).collect();
        assert_eq!(xs, [0.1, 0.2, 0.3]);
        let order: Vec<(i64, Option<usize>)> = r.curves.iter().map(|c| (c.submission_id, c.rank)).collect();
        assert_eq!(order, [(3, Some(1)), (4, Some(1)), (5, Some(3)), (7, Some(4))]);
        assert_eq!(r.curves[0].fractions, [1.0, 1.0, 1.0]);
        assert_eq!(r.curves[0].auc, Some(1.0));
        assert!(r.curves[0].baseline && !r.curves[2].baseline);
        assert_eq!(r.curves[2].solved, [2, 2, 0]);
        assert_eq!(r.curves[2].fractions, [1.0, 1.0, 0.0]);
        // (1 + 1) / 2 * 0.1 + (1 + 0) / 2 * 0.1, over 0.2.
        assert!((r.curves[2].auc.unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(r.curves[3].fractions, [0.5, 0.0, 0.0]);
        assert!((r.curves[3].auc.unwrap() - 0.125).abs() < 1e-12);
    }

    #[test]
    fn robustness_without_levels_has_no_auc() {
        // The 95% interval of 1 in 10 solved is (0.0179, 0.4042) (Wilson's, as R's prop.test without correction).
        let (lo, hi) = wilson(1, 10);
        assert!((lo - 0.017_875).abs() < 1e-5 && (hi - 0.404_155).abs() < 1e-5, "{lo} {hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        let (lo, hi) = wilson(100, 100);
        assert!(lo > 0.96 && lo < 0.97 && (hi - 1.0).abs() < 1e-12, "all solved still has an interval: {lo}");
        let (lo, hi) = wilson(50, 100);
        assert!((lo + hi - 1.0).abs() < 1e-12 && hi - lo < 0.2, "symmetric at a half: {lo} {hi}");
        let r = robustness(&[(1, None)], &[solved_entry(1, false, &[(1, Some(true))])]);
        assert!(r.levels.is_empty());
        assert_eq!(r.curves[0].auc, None);
        assert_eq!(r.curves[0].rank, None);
        assert!(r.curves[0].fractions.is_empty());
    }
}

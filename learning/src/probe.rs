//! Linear probes of the frozen instruction features (issue 13, L3): how much of what an
//! instruction states about its target (the sector word, the bearing in degrees, the distance in
//! metres) a linear map can read out of MiniLM's features. The policy sees the instruction only
//! through these features; at L3 (no hints) the bearing and distance it needs are in the text
//! alone, so a probe that cannot find them says a frozen linear read-out will not either.
//!
//! Each probe is ridge regression on standardised features, fitted on the training split's
//! instructions with its penalty chosen by 5-fold cross-validation there, and scored on the
//! test splits against the best constant guess. The labels come from the episode's geometry
//! (the target's bearing from the start pose, as the instruction generator states it), never
//! from parsing the text; the text is only looked at to tell which instructions state a
//! distance at all (a number followed by "m" or "metres").

use nalgebra::{DMatrix, DVector};
use openvln_benchmark::instruction::{
    SECTORS, horizontal_distance, relative_bearing_deg, round_degrees, round_distance, sector_of,
};
use openvln_nn::features::InstructionFeatures;
use openvln_schemas::EpisodeSpec;
use serde::Serialize;

use crate::LearnError;
use crate::instructions::InstructionBank;

/// Penalties tried, as multiples of the number of training rows.
pub const LAMBDAS: [f64; 7] = [1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0];
/// Cross-validation folds for the penalty.
pub const FOLDS: usize = 5;

/// What an instruction states about its target, from the episode's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stated {
    /// Index into [`SECTORS`].
    pub sector: usize,
    /// Whole degrees, positive to the left, in `(-180, 180]`.
    pub bearing_deg: f64,
    /// Horizontal distance from the start, metres, if the text states a distance.
    pub distance_m: Option<f64>,
}

impl Stated {
    pub fn of(spec: &EpisodeSpec) -> Self {
        let target = [spec.target.position[0], spec.target.position[1]];
        let deg = round_degrees(relative_bearing_deg(&spec.start, target)) as f64;
        let sector = SECTORS
            .iter()
            .position(|s| *s == sector_of(deg))
            .expect("sector_of returns one of SECTORS");
        Self {
            sector,
            bearing_deg: deg,
            distance_m: states_distance(&spec.instruction)
                .then(|| round_distance(horizontal_distance(&spec.start, target)) as f64),
        }
    }
}

/// Whether a text states a distance: a number followed by "m" or "metres".
pub fn states_distance(text: &str) -> bool {
    let words: Vec<&str> = text
        .split_whitespace()
        .map(|w| w.trim_matches(|c: char| !c.is_alphanumeric()))
        .collect();
    words.windows(2).any(|w| {
        !w[0].is_empty()
            && w[0].chars().all(|c| c.is_ascii_digit())
            && matches!(w[1], "m" | "metres")
    })
}

/// Which of an instruction's features a probe reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureView {
    /// The unit-length sentence embedding.
    Sentence,
    /// The mean of the token features (what a layer over the tokens starts from).
    TokenMean,
}

impl FeatureView {
    pub const ALL: [FeatureView; 2] = [FeatureView::Sentence, FeatureView::TokenMean];

    pub fn name(self) -> &'static str {
        match self {
            FeatureView::Sentence => "sentence",
            FeatureView::TokenMean => "token mean",
        }
    }

    pub fn of(self, f: &InstructionFeatures) -> Vec<f64> {
        match self {
            FeatureView::Sentence => f.sentence.iter().map(|&v| v as f64).collect(),
            FeatureView::TokenMean => {
                let dim = f.tokens.first().map_or(f.sentence.len(), Vec::len);
                let mut mean = vec![0.0; dim];
                for t in &f.tokens {
                    mean.iter_mut().zip(t).for_each(|(m, &v)| *m += v as f64);
                }
                let n = f.tokens.len().max(1) as f64;
                mean.iter_mut().for_each(|m| *m /= n);
                mean
            }
        }
    }
}

/// A ridge regression on standardised inputs with an unpenalised intercept.
#[derive(Debug, Clone)]
pub struct Ridge {
    mean: DVector<f64>,
    scale: DVector<f64>,
    /// `[d, k]`
    weights: DMatrix<f64>,
    /// `[k]`
    intercept: DVector<f64>,
}

impl Ridge {
    /// Fits `y` (`[n, k]`) from `x` (`[n, d]`), minimising `|y - f(x)|^2 + lambda * n * |w|^2`
    /// on the standardised `x` (a feature with no spread is left out).
    pub fn fit(x: &DMatrix<f64>, y: &DMatrix<f64>, lambda: f64) -> Result<Self, LearnError> {
        let (n, d) = x.shape();
        if n == 0 || y.nrows() != n {
            return Err(LearnError::Data(format!(
                "a probe needs as many targets as rows, and some: {n} rows, {} targets",
                y.nrows()
            )));
        }
        let mean = DVector::from_fn(d, |j, _| x.column(j).mean());
        let scale = DVector::from_fn(d, |j, _| {
            let sd = x.column(j).variance().sqrt();
            if sd > 1e-12 { 1.0 / sd } else { 0.0 }
        });
        let z = standardise(x, &mean, &scale);
        let intercept = DVector::from_fn(y.ncols(), |k, _| y.column(k).mean());
        let yc = DMatrix::from_fn(n, y.ncols(), |i, k| y[(i, k)] - intercept[k]);
        let mut gram = z.transpose() * &z;
        for j in 0..d {
            gram[(j, j)] += lambda * n as f64;
        }
        let rhs = z.transpose() * yc;
        let weights = match gram.clone().cholesky() {
            Some(c) => c.solve(&rhs),
            // Singular without a penalty (more features than rows): the least-norm solution.
            None => gram
                .svd(true, true)
                .solve(&rhs, 1e-12)
                .map_err(|e| LearnError::Data(format!("the probe's normal equations: {e}")))?,
        };
        Ok(Self {
            mean,
            scale,
            weights,
            intercept,
        })
    }

    /// `[n, k]` predictions.
    pub fn predict(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = standardise(x, &self.mean, &self.scale) * &self.weights;
        for mut row in out.row_iter_mut() {
            row += self.intercept.transpose();
        }
        out
    }
}

fn standardise(x: &DMatrix<f64>, mean: &DVector<f64>, scale: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, j| {
        (x[(i, j)] - mean[j]) * scale[j]
    })
}

/// One thing a probe reads out: how it is encoded as regression targets, decoded, and scored
/// (lower is better).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Task {
    Sector,
    Bearing,
    Distance,
}

impl Task {
    fn targets(self, s: &Stated) -> Vec<f64> {
        match self {
            Task::Sector => (0..SECTORS.len())
                .map(|k| if k == s.sector { 1.0 } else { 0.0 })
                .collect(),
            Task::Bearing => {
                let r = s.bearing_deg.to_radians();
                vec![r.cos(), r.sin()]
            }
            Task::Distance => vec![s.distance_m.unwrap_or(f64::NAN)],
        }
    }

    /// The error of one prediction row against the truth.
    fn error(self, prediction: &[f64], s: &Stated) -> f64 {
        match self {
            Task::Sector => {
                let best = argmax(prediction);
                if best == s.sector { 0.0 } else { 1.0 }
            }
            Task::Bearing => angle_gap_deg(
                prediction[1].atan2(prediction[0]).to_degrees(),
                s.bearing_deg,
            ),
            Task::Distance => (prediction[0] - s.distance_m.unwrap_or(f64::NAN)).abs(),
        }
    }

    fn applies(self, s: &Stated) -> bool {
        self != Task::Distance || s.distance_m.is_some()
    }
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (k, &x)| {
            if x > best.1 { (k, x) } else { best }
        })
        .0
}

/// The unsigned gap between two bearings, degrees in `[0, 180]`.
pub fn angle_gap_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// A probe of one task fitted on the training rows, with the constant it is compared against.
struct Fitted {
    task: Task,
    ridge: Ridge,
    lambda: f64,
    /// The best constant prediction on the training rows (the majority sector, the circular mean
    /// bearing, the mean distance).
    constant: Vec<f64>,
}

impl Fitted {
    fn fit(task: Task, x: &[Vec<f64>], stated: &[Stated]) -> Result<Self, LearnError> {
        let rows: Vec<usize> = (0..x.len()).filter(|&i| task.applies(&stated[i])).collect();
        if rows.len() < FOLDS {
            return Err(LearnError::Data(format!(
                "a probe of the {task:?} needs at least {FOLDS} training instructions that state it, got {}",
                rows.len()
            )));
        }
        let mut best = (f64::INFINITY, LAMBDAS[0]);
        for &lambda in &LAMBDAS {
            let mut errors = 0.0;
            for fold in 0..FOLDS {
                let (mut train, mut held) = (Vec::new(), Vec::new());
                for (k, &row) in rows.iter().enumerate() {
                    if k % FOLDS == fold {
                        &mut held
                    } else {
                        &mut train
                    }
                    .push(row);
                }
                let ridge = fit_rows(task, x, stated, &train, lambda)?;
                errors += score(task, &ridge, x, stated, &held).0 * held.len() as f64;
            }
            if errors < best.0 {
                best = (errors, lambda);
            }
        }
        let ridge = fit_rows(task, x, stated, &rows, best.1)?;
        let targets: Vec<Vec<f64>> = rows.iter().map(|&i| task.targets(&stated[i])).collect();
        let constant = (0..targets[0].len())
            .map(|k| targets.iter().map(|t| t[k]).sum::<f64>() / targets.len() as f64)
            .collect();
        Ok(Self {
            task,
            ridge,
            lambda: best.1,
            constant,
        })
    }

    /// (mean error, mean error of the constant, rows scored) on the rows of `x` it applies to.
    fn score(&self, x: &[Vec<f64>], stated: &[Stated]) -> (f64, f64, usize) {
        let rows: Vec<usize> = (0..x.len())
            .filter(|&i| self.task.applies(&stated[i]))
            .collect();
        let (probe, n) = score(self.task, &self.ridge, x, stated, &rows);
        let constant = rows
            .iter()
            .map(|&i| self.task.error(&self.constant, &stated[i]))
            .sum::<f64>()
            / n.max(1) as f64;
        (probe, if n == 0 { f64::NAN } else { constant }, n)
    }
}

fn matrix(x: &[Vec<f64>], rows: &[usize]) -> DMatrix<f64> {
    let d = x.first().map_or(0, Vec::len);
    DMatrix::from_fn(rows.len(), d, |i, j| x[rows[i]][j])
}

fn fit_rows(
    task: Task,
    x: &[Vec<f64>],
    stated: &[Stated],
    rows: &[usize],
    lambda: f64,
) -> Result<Ridge, LearnError> {
    let targets: Vec<Vec<f64>> = rows.iter().map(|&i| task.targets(&stated[i])).collect();
    let k = targets.first().map_or(0, Vec::len);
    let y = DMatrix::from_fn(rows.len(), k, |i, j| targets[i][j]);
    Ridge::fit(&matrix(x, rows), &y, lambda)
}

/// (mean error, rows) of `ridge` on `rows`.
fn score(
    task: Task,
    ridge: &Ridge,
    x: &[Vec<f64>],
    stated: &[Stated],
    rows: &[usize],
) -> (f64, usize) {
    if rows.is_empty() {
        return (f64::NAN, 0);
    }
    let p = ridge.predict(&matrix(x, rows));
    let total: f64 = rows
        .iter()
        .enumerate()
        .map(|(r, &i)| {
            let row: Vec<f64> = p.row(r).iter().copied().collect();
            task.error(&row, &stated[i])
        })
        .sum();
    (total / rows.len() as f64, rows.len())
}

/// One feature view's probes scored on one split.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeRow {
    pub features: FeatureView,
    pub split: String,
    pub episodes: usize,
    /// Share of episodes whose sector the probe names, and the majority sector's share.
    pub sector_accuracy: f64,
    pub sector_constant: f64,
    /// Mean unsigned bearing error, degrees, and that of the training split's circular mean.
    pub bearing_error_deg: f64,
    pub bearing_constant_deg: f64,
    /// Episodes whose instruction states a distance; the probe's mean absolute error on them and
    /// that of the training mean, metres.
    pub distance_episodes: usize,
    pub distance_error_m: f64,
    pub distance_constant_m: f64,
    /// The penalties cross-validation chose (sector, bearing, distance), times the row count.
    pub lambdas: [f64; 3],
}

/// Fits the three probes on `train` for every feature view and scores them on each of `tests`
/// (named splits), with the instructions' features from `bank`.
pub fn probe(
    train: &[EpisodeSpec],
    tests: &[(String, Vec<EpisodeSpec>)],
    bank: &InstructionBank,
) -> Result<Vec<ProbeRow>, LearnError> {
    let read = |episodes: &[EpisodeSpec], view: FeatureView| -> Result<_, LearnError> {
        let x = episodes
            .iter()
            .map(|e| Ok(view.of(bank.get(&e.instruction)?.as_ref())))
            .collect::<Result<Vec<_>, LearnError>>()?;
        Ok((x, episodes.iter().map(Stated::of).collect::<Vec<_>>()))
    };
    let mut rows = Vec::new();
    for view in FeatureView::ALL {
        let (x, stated) = read(train, view)?;
        let fitted = [Task::Sector, Task::Bearing, Task::Distance]
            .map(|task| Fitted::fit(task, &x, &stated));
        let [sector, bearing, distance] = fitted;
        let (sector, bearing, distance) = (sector?, bearing?, distance?);
        for (name, episodes) in tests {
            let (x, stated) = read(episodes, view)?;
            let (sector_error, sector_constant, n) = sector.score(&x, &stated);
            let (bearing_error, bearing_constant, _) = bearing.score(&x, &stated);
            let (distance_error, distance_constant, stating) = distance.score(&x, &stated);
            rows.push(ProbeRow {
                features: view,
                split: name.clone(),
                episodes: n,
                sector_accuracy: 1.0 - sector_error,
                sector_constant: 1.0 - sector_constant,
                bearing_error_deg: bearing_error,
                bearing_constant_deg: bearing_constant,
                distance_episodes: stating,
                distance_error_m: distance_error,
                distance_constant_m: distance_constant,
                lambdas: [sector.lambda, bearing.lambda, distance.lambda],
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[ProbeRow]) -> String {
    let mut out = String::from(
        "| features | split | n | sector accuracy (majority) | bearing error, deg (constant) | n stating a distance | distance error, m (constant) |\n|---|---|---:|---|---|---:|---|\n",
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {:.1}% ({:.1}%) | {:.1} ({:.1}) | {} | {:.1} ({:.1}) |\n",
            r.features.name(),
            r.split,
            r.episodes,
            100.0 * r.sector_accuracy,
            100.0 * r.sector_constant,
            r.bearing_error_deg,
            r.bearing_constant_deg,
            r.distance_episodes,
            r.distance_error_m,
            r.distance_constant_m,
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ridge_matches_the_closed_form_of_one_feature() {
        // x = 1, 2, 3; y = 2x. Standardised, z = (x - 2) / sqrt(2/3), so z'z = 3 and
        // z'(y - 4) = 4 sqrt(3/2), and the prediction at x = 4 is 4 + 4 / (1 + lambda).
        let x = DMatrix::from_column_slice(3, 1, &[1.0, 2.0, 3.0]);
        let y = DMatrix::from_column_slice(3, 1, &[2.0, 4.0, 6.0]);
        let at4 = DMatrix::from_column_slice(1, 1, &[4.0]);
        for lambda in [0.0, 1.0, 3.0] {
            let p = Ridge::fit(&x, &y, lambda).unwrap().predict(&at4)[(0, 0)];
            assert!(
                (p - (4.0 + 4.0 / (1.0 + lambda))).abs() < 1e-9,
                "{lambda}: {p}"
            );
        }
    }

    #[test]
    fn a_constant_feature_is_left_out_and_more_features_than_rows_still_fit() {
        let x = DMatrix::from_row_slice(2, 3, &[1.0, 5.0, 0.0, 3.0, 5.0, 1.0]);
        let y = DMatrix::from_column_slice(2, 1, &[0.0, 1.0]);
        let p = Ridge::fit(&x, &y, 0.0).unwrap().predict(&x);
        assert!(
            (p[(0, 0)] - 0.0).abs() < 1e-9 && (p[(1, 0)] - 1.0).abs() < 1e-9,
            "{p}"
        );
        assert!(Ridge::fit(&x, &DMatrix::zeros(1, 1), 0.0).is_err());
    }

    #[test]
    fn bearing_gaps_wrap() {
        assert_eq!(angle_gap_deg(170.0, -170.0), 20.0);
        assert_eq!(angle_gap_deg(-90.0, 90.0), 180.0);
        assert_eq!(angle_gap_deg(10.0, 10.0), 0.0);
        assert_eq!(angle_gap_deg(0.0, 359.0), 1.0);
    }

    /// Episodes whose instruction states the sector word (and for some the distance) of a
    /// target placed around the start: hashed word features carry the sector word, so the probe
    /// must find it, and the bearing within the sector's width.
    fn episodes(n: usize, seed: u64) -> Vec<EpisodeSpec> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let deg: f64 = rng.random_range(-179.0..180.0);
                let dist: f64 = rng.random_range(50.0..400.0);
                let r = deg.to_radians();
                let mut e = crate::synthetic::spec(&format!("p{i}"));
                e.start = openvln_schemas::Pose::level([100.0, 100.0, 10.0], 0.0);
                e.target.position = [100.0 + dist * r.cos(), 100.0 + dist * r.sin(), 5.0];
                let sector = sector_of(round_degrees(deg) as f64);
                let d = openvln_benchmark::instruction::round_distance(dist);
                e.instruction = if i % 2 == 0 {
                    format!("fly to the target at your {sector}, about {d} metres away.")
                } else {
                    format!("the target is at your {sector} go there")
                };
                e
            })
            .collect()
    }

    #[test]
    fn hashed_sector_words_are_found_and_scored_against_the_majority() {
        let (train, test) = (episodes(400, 1), episodes(120, 2));
        let texts: Vec<&str> = train
            .iter()
            .chain(&test)
            .map(|e| e.instruction.as_str())
            .collect();
        let bank = crate::instructions::InstructionBank::hashed(&texts);
        let rows = probe(&train, &[("test".into(), test)], &bank).unwrap();
        assert_eq!(rows.len(), 2);
        let mean = rows
            .iter()
            .find(|r| r.features == FeatureView::TokenMean)
            .unwrap();
        assert_eq!(mean.episodes, 120);
        assert_eq!(mean.distance_episodes, 60);
        assert!(mean.sector_accuracy > 0.9, "{mean:?}");
        assert!(mean.sector_constant < 0.3, "{mean:?}");
        // A sector is 45 degrees wide: knowing it leaves about 11 degrees of error.
        assert!(mean.bearing_error_deg < 25.0, "{mean:?}");
        assert!(mean.bearing_constant_deg > 60.0, "{mean:?}");
        // One hashed word per distance does not make a linear scale of it; the probe is scored,
        // not required to beat the constant here.
        assert!(mean.distance_error_m.is_finite() && mean.distance_constant_m > 0.0);
        let table = markdown(&rows);
        assert!(table.contains("| token mean | test | 120 |"), "{table}");
    }
}

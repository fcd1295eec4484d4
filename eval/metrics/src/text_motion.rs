//! Text-motion metrics (reference §7.3; the definitions of Guo et al. 2022, used unchanged by
//! MoMask and MaskControl): they compare embeddings of an evaluator network, one vector per text
//! and one per motion, and know nothing of the network itself.
//!
//! - [`fid`]: Fréchet distance between Gaussian fits of two sets of motion embeddings;
//! - [`r_precision`] and [`matching_score`]: how near each text lies to its own motion among the
//!   motions of its batch of 32;
//! - [`diversity`] and [`multimodality`]: mean distances between random pairs of motions;
//! - [`MeanInterval`]: mean and 95 % confidence interval over repeated evaluations.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The reference's evaluation seed: diversity's random pairs and the fixed shuffle that mixes
/// labels within each batch of 32.
pub const EVALUATION_SEED: u64 = 10107;

/// The batch size of R-precision and the matching score in the literature.
pub const BATCH: usize = 32;
/// The number of random pairs diversity averages over (100 when there are at most 300 motions).
pub const DIVERSITY_PAIRS: usize = 300;

fn l2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

/// Mean and sample covariance (`np.cov(rowvar=False)`, divisor n - 1) of the rows of `x`.
fn gaussian_fit(x: &[Vec<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let (n, d) = (x.len(), x[0].len());
    let m = DMatrix::from_fn(n, d, |i, j| x[i][j]);
    let mean = DVector::from_fn(d, |j, _| m.column(j).mean());
    let centred = DMatrix::from_fn(n, d, |i, j| m[(i, j)] - mean[j]);
    let cov = centred.transpose() * &centred / (n as f64 - 1.0);
    (mean, cov)
}

/// Symmetric square root of a symmetric positive semi-definite matrix, through its
/// eigendecomposition; rounding's small negative eigenvalues count as zero.
fn psd_sqrt(a: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = SymmetricEigen::new(a.clone());
    let roots = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&roots) * eig.eigenvectors.transpose()
}

/// Fréchet inception distance between the Gaussian fits of `a` and `b` (rows are embeddings):
/// `‖μa − μb‖² + Tr(Σa + Σb − 2 (Σa Σb)^½)`.
///
/// `Tr (Σa Σb)^½` is computed as `Tr (Σa^½ Σb Σa^½)^½`: the two matrices have the same eigenvalues,
/// and the second is symmetric, so two symmetric eigendecompositions replace the general matrix
/// square root (scipy's `sqrtm`, with its complex round-off and 1e-6 diagonal fallback).
///
/// # Panics
/// If either set has fewer than two rows or the rows differ in length.
pub fn fid(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    assert!(a.len() >= 2 && b.len() >= 2, "FID needs at least two embeddings per set");
    assert!(a.iter().chain(b).all(|r| r.len() == a[0].len()), "FID: embeddings differ in length");
    let (mu_a, cov_a) = gaussian_fit(a);
    let (mu_b, cov_b) = gaussian_fit(b);
    let root_a = psd_sqrt(&cov_a);
    let inner = &root_a * &cov_b * &root_a;
    let inner = (&inner + inner.transpose()) / 2.0;
    let cross: f64 = SymmetricEigen::new(inner).eigenvalues.iter().map(|l| l.max(0.0).sqrt()).sum();
    (mu_a - mu_b).norm_squared() + cov_a.trace() + cov_b.trace() - 2.0 * cross
}

/// The full batches of `BATCH` rows (the literature's loader drops the last, partial batch).
fn batches(n: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    (0..n / BATCH).map(|b| b * BATCH..(b + 1) * BATCH)
}

/// R-precision top-1, top-2 and top-3: within each batch of 32, the share of texts whose own
/// motion (same row) is among the k motions nearest to it (Euclidean; a tie counts against it).
/// Rows beyond the last full batch are not used; `None` when there is no full batch.
pub fn r_precision(text: &[Vec<f64>], motion: &[Vec<f64>]) -> Option<[f64; 3]> {
    r_precision_of_ranks(&r_precision_ranks(text, motion))
}

/// [`r_precision`] from the ranks [`r_precision_ranks`] gave (for a caller that keeps them).
pub fn r_precision_of_ranks(ranks: &[usize]) -> Option<[f64; 3]> {
    let share = |k: usize| ranks.iter().filter(|&&r| r <= k).count() as f64 / ranks.len() as f64;
    (!ranks.is_empty()).then(|| [share(0), share(1), share(2)])
}

/// Each text's rank in [`r_precision`]: how many other motions of its batch lie at least as
/// near to it as its own (0: its own is the nearest; top-k holds it when the rank is below k),
/// one per row of the full batches. Two methods scored on the same texts compare crop by crop.
pub fn r_precision_ranks(text: &[Vec<f64>], motion: &[Vec<f64>]) -> Vec<usize> {
    assert_eq!(text.len(), motion.len(), "R-precision: one motion per text");
    batches(text.len())
        .flat_map(|batch| {
            batch.clone().map(move |i| {
                let own = l2(&text[i], &motion[i]);
                batch.clone().filter(|&j| j != i && l2(&text[i], &motion[j]) <= own).count()
            })
        })
        .collect()
}

/// Matching score: the mean distance between each text and its own motion, over the same full
/// batches as [`r_precision`]; `None` when there is no full batch.
pub fn matching_score(text: &[Vec<f64>], motion: &[Vec<f64>]) -> Option<f64> {
    let own = matching_distances(text, motion);
    (!own.is_empty()).then(|| own.iter().sum::<f64>() / own.len() as f64)
}

/// Each text's distance to its own motion over the full batches: what [`matching_score`]
/// averages (for a caller that compares two methods text by text).
pub fn matching_distances(text: &[Vec<f64>], motion: &[Vec<f64>]) -> Vec<f64> {
    assert_eq!(text.len(), motion.len(), "matching score: one motion per text");
    (0..text.len() / BATCH * BATCH).map(|i| l2(&text[i], &motion[i])).collect()
}

/// Diversity over given index pairs: the mean distance between `x[first[i]]` and `x[second[i]]`.
pub fn diversity_of_pairs(x: &[Vec<f64>], first: &[usize], second: &[usize]) -> f64 {
    assert_eq!(first.len(), second.len(), "diversity: pair lists differ in length");
    first.iter().zip(second).map(|(&i, &j)| l2(&x[i], &x[j])).sum::<f64>() / first.len() as f64
}

/// The literature's random pairs: two independent draws of `DIVERSITY_PAIRS` indices without
/// replacement (100 when there are at most 300 motions), from `seed`.
pub fn diversity_pairs(n: usize, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let times = if n > DIVERSITY_PAIRS { DIVERSITY_PAIRS } else { 100.min(n) };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw = || rand::seq::index::sample(&mut rng, n, times).into_vec();
    (draw(), draw())
}

/// Diversity of a set of motion embeddings on [`diversity_pairs`] from `seed`.
pub fn diversity(x: &[Vec<f64>], seed: u64) -> f64 {
    let (first, second) = diversity_pairs(x.len(), seed);
    diversity_of_pairs(x, &first, &second)
}

/// Multimodality: for each text, the mean distance between `pairs` random pairs of the motions
/// generated for it (each pair two distinct generations), averaged over the texts. `groups[t]`
/// holds the embeddings of text t's generations; texts with fewer than two are skipped.
pub fn multimodality(groups: &[Vec<Vec<f64>>], pairs: usize, seed: u64) -> f64 {
    use rand::RngExt;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let per_text: Vec<f64> = groups
        .iter()
        .filter(|g| g.len() >= 2)
        .map(|g| {
            let sum: f64 = (0..pairs)
                .map(|_| {
                    let i = rng.random_range(0..g.len());
                    let j = (i + rng.random_range(1..g.len())) % g.len();
                    l2(&g[i], &g[j])
                })
                .sum();
            sum / pairs as f64
        })
        .collect();
    per_text.iter().sum::<f64>() / per_text.len().max(1) as f64
}

/// A figure over repeated evaluations: the mean and the half-width of its 95 % confidence interval,
/// `1.96 σ / √n` with the population standard deviation (`np.std`), as the literature reports.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanInterval {
    pub mean: f64,
    pub ci95: f64,
}

impl MeanInterval {
    /// # Panics
    /// On an empty list.
    pub fn of(values: &[f64]) -> Self {
        assert!(!values.is_empty(), "a mean of no repeats");
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Self { mean, ci95: 1.96 * std / n.sqrt() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a deterministic pseudo-random cloud (no RNG crate in the expected values).
    fn cloud(n: usize, d: usize, shift: f64) -> Vec<Vec<f64>> {
        (0..n).map(|i| (0..d).map(|j| ((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0 + shift).collect()).collect()
    }

    #[test]
    fn fid_of_a_set_against_itself_is_zero() {
        let a = cloud(100, 6, 0.0);
        assert!(fid(&a, &a).abs() < 1e-9, "{}", fid(&a, &a));
    }

    #[test]
    fn fid_of_shifted_gaussians_is_the_closed_form() {
        // Same covariance, mean shifted by s in every one of d dimensions: FID = d s².
        let a = cloud(100, 5, 0.0);
        let b = cloud(100, 5, 0.3);
        assert!((fid(&a, &b) - 5.0 * 0.09).abs() < 1e-9, "{}", fid(&a, &b));
        // Diagonal covariances σa², σb²: FID = Σ (σa − σb)². Points ±σ on each axis in turn.
        let axes = |sigma: f64| -> Vec<Vec<f64>> {
            (0..3).flat_map(|k| [1.0, -1.0].map(|s| (0..3).map(|j| if j == k { s * sigma } else { 0.0 }).collect())).collect()
        };
        // Each axis' variance is 2 σ² / (6 − 1).
        let (va, vb) = (2.0 * 1.0 / 5.0, 2.0 * 4.0 / 5.0);
        let expected = 3.0 * (f64::sqrt(va) - f64::sqrt(vb)).powi(2);
        assert!((fid(&axes(1.0), &axes(2.0)) - expected).abs() < 1e-9);
    }

    #[test]
    fn perfectly_matched_embeddings() {
        let motion = cloud(64, 4, 0.0);
        let r = r_precision(&motion, &motion).unwrap();
        assert_eq!(r, [1.0, 1.0, 1.0]);
        assert_eq!(matching_score(&motion, &motion), Some(0.0));
        // Texts paired with the wrong motions (one place along) rank them far worse.
        let mut shifted = motion.clone();
        shifted.rotate_left(1);
        assert!(r_precision(&motion, &shifted).unwrap()[2] < 0.5);
        assert_eq!(r_precision(&motion[..31], &motion[..31]), None);
    }

    #[test]
    fn diversity_of_a_point_is_zero_and_pairs_are_distinct_draws() {
        assert_eq!(diversity(&vec![vec![1.0, 2.0]; 500], 1), 0.0);
        let (a, b) = diversity_pairs(500, 3);
        assert_eq!((a.len(), b.len()), (300, 300));
        let mut sorted = a.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 300, "drawn without replacement");
        assert_eq!(diversity_pairs(200, 3).0.len(), 100);
        // Two points 3 apart, every pair distinct: diversity 3.
        let two = vec![vec![0.0], vec![3.0]];
        assert_eq!(diversity_of_pairs(&two, &[0, 1], &[1, 0]), 3.0);
    }

    #[test]
    fn multimodality_of_identical_generations_is_zero() {
        let same = vec![vec![vec![1.0, 1.0]; 5]; 3];
        assert_eq!(multimodality(&same, 10, 0), 0.0);
        let two = vec![vec![vec![0.0], vec![2.0]]];
        assert_eq!(multimodality(&two, 10, 0), 2.0);
    }

    #[test]
    fn confidence_interval() {
        let m = MeanInterval::of(&[1.0, 3.0]);
        assert_eq!(m.mean, 2.0);
        assert!((m.ci95 - 1.96 / f64::sqrt(2.0)).abs() < 1e-12);
    }
}

//! [`PointIndex`]: nearest-neighbour queries over a point set (a scan, or
//! samples on a mesh), a kd-tree (kiddo). World frame, metres.

use std::num::NonZero;

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// A kd-tree over points (metres).
pub struct PointIndex {
    tree: ImmutableKdTree<f32, 3>,
    len: usize,
}

impl std::fmt::Debug for PointIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointIndex")
            .field("points", &self.len)
            .finish()
    }
}

impl PointIndex {
    /// Builds the tree over `points` (metres; may be empty).
    pub fn new(points: &[Vec3]) -> Self {
        let rows: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        Self {
            tree: ImmutableKdTree::new_from_slice(&rows),
            len: points.len(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the index holds no points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// (index, distance in metres) of the nearest point; the index holds
    /// at least one point.
    pub fn nearest(&self, q: Vec3) -> (usize, f32) {
        assert!(self.len > 0, "nearest point of an empty index");
        let n = self.tree.nearest_one::<SquaredEuclidean>(&q.to_array());
        (n.item as usize, n.distance.max(0.0).sqrt())
    }

    /// Indices of the `k` nearest points (at most all of them), nearest
    /// first; none for an empty index.
    pub fn nearest_k(&self, q: Vec3, k: usize) -> Vec<usize> {
        let Some(k) = NonZero::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .nearest_n::<SquaredEuclidean>(&q.to_array(), k)
            .into_iter()
            .map(|n| n.item as usize)
            .collect()
    }

    /// Indices of the points within `radius` metres of `q`, in no order.
    pub fn within(&self, q: Vec3, radius: f32) -> Vec<usize> {
        if self.len == 0 {
            return Vec::new();
        }
        self.tree
            .within_unsorted::<SquaredEuclidean>(&q.to_array(), radius * radius)
            .into_iter()
            .map(|n| n.item as usize)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_match_brute_force() {
        let mut s = 7u64;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let pts: Vec<Vec3> = (0..500).map(|_| Vec3::new(u(), u(), u())).collect();
        let index = PointIndex::new(&pts);
        assert_eq!(index.len(), 500);
        for _ in 0..200 {
            let q = Vec3::new(u(), u(), u()) * 1.5;
            let mut by: Vec<(f32, usize)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (p.distance(q), i))
                .collect();
            by.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (i, d) = index.nearest(q);
            assert_eq!(i, by[0].1);
            assert!((d - by[0].0).abs() < 1e-6);
            let k: Vec<usize> = by[..8].iter().map(|x| x.1).collect();
            assert_eq!(index.nearest_k(q, 8), k);
            let mut w = index.within(q, 0.2);
            w.sort();
            let mut wb: Vec<usize> = by.iter().filter(|x| x.0 <= 0.2).map(|x| x.1).collect();
            wb.sort();
            assert_eq!(w, wb);
        }
        assert_eq!(index.nearest_k(Vec3::ZERO, 1000).len(), 500);
        let empty = PointIndex::new(&[]);
        assert!(empty.is_empty());
        assert!(empty.nearest_k(Vec3::ZERO, 3).is_empty());
        assert!(empty.within(Vec3::ZERO, 1.0).is_empty());
    }
}

//! A bounding volume hierarchy over a mesh's triangles (binned SAH), for ray casting in the
//! ground-truth renderer and for point-on-surface checks: closest hit with barycentrics, and an
//! any-hit query for shadow rays.

use glam::Vec3;

use super::TriMesh;

/// The closest intersection of a ray with the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray, in units of the direction's length.
    pub t: f32,
    /// Index of the triangle in the mesh.
    pub triangle: u32,
    /// Barycentric weights of corners 1 and 2 (corner 0 has 1 − u − v).
    pub u: f32,
    /// See `u`.
    pub v: f32,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    min: Vec3,
    max: Vec3,
    /// Leaves: first triangle slot; inner nodes: index of the left child (right = left + 1).
    first: u32,
    /// Triangles in a leaf; 0 for inner nodes.
    count: u32,
}

/// Triangle in the form Möller–Trumbore wants: a corner and two edges.
#[derive(Clone, Copy, Debug)]
struct Tri {
    v0: Vec3,
    e1: Vec3,
    e2: Vec3,
}

/// The hierarchy; triangles are stored in leaf order.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
    /// Mesh triangle index of each slot.
    order: Vec<u32>,
}

const BINS: usize = 12;
const LEAF_SIZE: usize = 4;

fn area(min: Vec3, max: Vec3) -> f32 {
    let d = (max - min).max(Vec3::ZERO);
    2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
}

impl Bvh {
    /// Build the hierarchy over a mesh's triangles (binned surface-area heuristic).
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.triangles.len();
        let corners: Vec<[Vec3; 3]> = (0..n).map(|t| mesh.corners(t)).collect();
        let centroids: Vec<Vec3> = corners.iter().map(|c| (c[0] + c[1] + c[2]) / 3.0).collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = vec![Node {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
            first: 0,
            count: n as u32,
        }];
        let mut stack = vec![0usize];
        while let Some(ni) = stack.pop() {
            let (first, count) = (nodes[ni].first as usize, nodes[ni].count as usize);
            let slots = &mut order[first..first + count];
            let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            let (mut clo, mut chi) = (lo, hi);
            for &t in slots.iter() {
                for c in corners[t as usize] {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
                clo = clo.min(centroids[t as usize]);
                chi = chi.max(centroids[t as usize]);
            }
            nodes[ni].min = lo;
            nodes[ni].max = hi;
            if count <= LEAF_SIZE {
                continue;
            }
            // Binned SAH over the widest centroid axis.
            let extent = chi - clo;
            let axis = if extent.x >= extent.y && extent.x >= extent.z {
                0
            } else if extent.y >= extent.z {
                1
            } else {
                2
            };
            if extent[axis] <= 0.0 {
                continue;
            }
            let bin_of = |t: u32| {
                let f = (centroids[t as usize][axis] - clo[axis]) / extent[axis];
                ((f * BINS as f32) as usize).min(BINS - 1)
            };
            let mut bin_count = [0usize; BINS];
            let mut bin_lo = [Vec3::splat(f32::INFINITY); BINS];
            let mut bin_hi = [Vec3::splat(f32::NEG_INFINITY); BINS];
            for &t in slots.iter() {
                let b = bin_of(t);
                bin_count[b] += 1;
                for c in corners[t as usize] {
                    bin_lo[b] = bin_lo[b].min(c);
                    bin_hi[b] = bin_hi[b].max(c);
                }
            }
            let mut best = (f32::INFINITY, 0);
            for split in 1..BINS {
                let side = |range: std::ops::Range<usize>| {
                    range.fold(
                        (
                            0usize,
                            Vec3::splat(f32::INFINITY),
                            Vec3::splat(f32::NEG_INFINITY),
                        ),
                        |(n, l, h), b| (n + bin_count[b], l.min(bin_lo[b]), h.max(bin_hi[b])),
                    )
                };
                let (nl, ll, lh) = side(0..split);
                let (nr, rl, rh) = side(split..BINS);
                if nl == 0 || nr == 0 {
                    continue;
                }
                let cost = nl as f32 * area(ll, lh) + nr as f32 * area(rl, rh);
                if cost < best.0 {
                    best = (cost, split);
                }
            }
            if best.0 >= count as f32 * area(lo, hi) && count <= 16 {
                continue;
            }
            let split = if best.0.is_finite() { best.1 } else { BINS / 2 };
            let mid = partition(slots, |t| bin_of(t) < split);
            let mid = if mid == 0 || mid == count {
                count / 2
            } else {
                mid
            };
            let left = nodes.len();
            nodes.push(Node {
                min: lo,
                max: hi,
                first: first as u32,
                count: mid as u32,
            });
            nodes.push(Node {
                min: lo,
                max: hi,
                first: (first + mid) as u32,
                count: (count - mid) as u32,
            });
            nodes[ni].first = left as u32;
            nodes[ni].count = 0;
            stack.push(left);
            stack.push(left + 1);
        }
        let tris = order
            .iter()
            .map(|&t| {
                let [a, b, c] = corners[t as usize];
                Tri {
                    v0: a,
                    e1: b - a,
                    e2: c - a,
                }
            })
            .collect();
        Bvh { nodes, tris, order }
    }

    fn slab(node: &Node, origin: Vec3, inv: Vec3, t_max: f32) -> Option<f32> {
        let t0 = (node.min - origin) * inv;
        let t1 = (node.max - origin) * inv;
        let near = t0.min(t1).max_element().max(0.0);
        let far = t0.max(t1).min_element().min(t_max);
        (near <= far).then_some(near)
    }

    #[inline]
    fn intersect_tri(tri: &Tri, origin: Vec3, dir: Vec3, t_max: f32) -> Option<(f32, f32, f32)> {
        let p = dir.cross(tri.e2);
        let det = tri.e1.dot(p);
        if det.abs() < 1e-12 {
            return None;
        }
        let inv = 1.0 / det;
        let s = origin - tri.v0;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(tri.e1);
        let v = dir.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = tri.e2.dot(q) * inv;
        (t > 0.0 && t < t_max).then_some((t, u, v))
    }

    /// Walk the tree nearest child first; with `any`, stop at the first hit.
    fn traverse(&self, origin: Vec3, dir: Vec3, mut t_max: f32, any: bool) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        // A zero component would make 0 · ∞ = NaN in the slab test; a tiny one is exact enough.
        let safe = Vec3::select(dir.abs().cmplt(Vec3::splat(1e-30)), Vec3::splat(1e-30), dir);
        let inv = safe.recip();
        let mut best: Option<Hit> = None;
        let mut stack = [0u32; 64];
        let mut top = 0usize;
        Self::slab(&self.nodes[0], origin, inv, t_max)?;
        stack[top] = 0;
        top += 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if node.count > 0 {
                let first = node.first as usize;
                for slot in first..first + node.count as usize {
                    if let Some((t, u, v)) =
                        Self::intersect_tri(&self.tris[slot], origin, dir, t_max)
                    {
                        t_max = t;
                        best = Some(Hit {
                            t,
                            triangle: self.order[slot],
                            u,
                            v,
                        });
                        if any {
                            return best;
                        }
                    }
                }
                continue;
            }
            let (l, r) = (node.first as usize, node.first as usize + 1);
            let dl = Self::slab(&self.nodes[l], origin, inv, t_max);
            let dr = Self::slab(&self.nodes[r], origin, inv, t_max);
            // Push the farther child first so the nearer one is visited next.
            match (dl, dr) {
                (Some(a), Some(b)) => {
                    let (near, far) = if a <= b { (l, r) } else { (r, l) };
                    stack[top] = far as u32;
                    stack[top + 1] = near as u32;
                    top += 2;
                }
                (Some(_), None) => {
                    stack[top] = l as u32;
                    top += 1;
                }
                (None, Some(_)) => {
                    stack[top] = r as u32;
                    top += 1;
                }
                (None, None) => {}
            }
        }
        best
    }

    /// The closest hit with `0 < t < t_max`.
    pub fn intersect(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        self.traverse(origin, dir, t_max, false)
    }

    /// Whether anything is hit with `0 < t < t_max` (shadow rays).
    pub fn occluded(&self, origin: Vec3, dir: Vec3, t_max: f32) -> bool {
        self.traverse(origin, dir, t_max, true).is_some()
    }

    /// Bounds of the whole mesh.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (self.nodes[0].min, self.nodes[0].max)
    }
}

/// Move the items satisfying `pred` to the front; returns how many there are.
fn partition(items: &mut [u32], pred: impl Fn(u32) -> bool) -> usize {
    let mut i = 0;
    for j in 0..items.len() {
        if pred(items[j]) {
            items.swap(i, j);
            i += 1;
        }
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::marching::{Grid, marching_cubes};
    use crate::rng::Rng;

    /// Brute force over all triangles.
    fn brute(mesh: &TriMesh, o: Vec3, d: Vec3) -> Option<(f32, u32)> {
        let mut best: Option<(f32, u32)> = None;
        for t in 0..mesh.triangles.len() {
            let [a, b, c] = mesh.corners(t);
            let tri = Tri {
                v0: a,
                e1: b - a,
                e2: c - a,
            };
            if let Some((dist, _, _)) = Bvh::intersect_tri(&tri, o, d, f32::INFINITY)
                && best.is_none_or(|(bt, _)| dist < bt)
            {
                best = Some((dist, t as u32));
            }
        }
        best
    }

    #[test]
    fn matches_brute_force_on_a_blobby_mesh() {
        let grid = Grid::covering(Vec3::splat(-1.0), Vec3::splat(1.0), 24);
        let values =
            grid.sample(|p| p.length() - 0.6 + 0.15 * (5.0 * p.x).sin() * (4.0 * p.y).cos());
        let mesh = marching_cubes(&grid, &values, 0.0);
        let bvh = Bvh::new(&mesh);
        let mut rng = Rng::new(3);
        let mut hits = 0;
        for _ in 0..2000 {
            let o = Vec3::new(
                rng.uniform(-2.0, 2.0),
                rng.uniform(-2.0, 2.0),
                rng.uniform(-2.0, 2.0),
            );
            let d = (Vec3::new(
                rng.uniform(-0.5, 0.5),
                rng.uniform(-0.5, 0.5),
                rng.uniform(-0.5, 0.5),
            ) - o)
                .normalize();
            let got = bvh.intersect(o, d, f32::INFINITY);
            let want = brute(&mesh, o, d);
            assert_eq!(got.is_some(), want.is_some());
            if let (Some(h), Some((t, _))) = (got, want) {
                hits += 1;
                assert!((h.t - t).abs() < 1e-5);
                let [a, b, c] = mesh.corners(h.triangle as usize);
                let p = a * (1.0 - h.u - h.v) + b * h.u + c * h.v;
                assert!((p - (o + d * h.t)).length() < 1e-4);
                assert!(bvh.occluded(o, d, h.t + 1e-3));
                assert!(!bvh.occluded(o, d, h.t * 0.999));
            }
        }
        assert!(hits > 500);
    }
}

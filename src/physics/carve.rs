//! Convex parts carved out of a closed mesh by an octree: each cell's share of the solid (its
//! triangles clipped to the cell, and the cell corners inside the mesh) is replaced by its convex
//! hull, and a cell whose hull stands more than a tolerance proud of the mesh is split. Adjacent
//! parts whose joint hull still keeps within the tolerance are then merged.
//!
//! Unlike V-HACD's voxel hulls, which fill concavities smaller than their concavity threshold
//! (a shoe's collar opening), the parts follow the surface to the tolerance wherever the cells
//! can get small enough, and cover the whole solid: every point of it lies in some cell's share,
//! which lies in that cell's hull.

use std::collections::HashSet;

use glam::Vec3;
use rapier3d::parry::shape::TriMeshFlags;
use rapier3d::prelude::*;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use crate::mesh::bvh::Bvh;

/// The smallest cell the octree splits to, as a fraction of the mesh's largest extent: about
/// 2.3 mm on a 30 cm shoe. A cell this small is kept even if its hull is further proud.
const MIN_CELL_FRACTION: f32 = 1.0 / 128.0;

/// The largest cell judged, as a fraction of the mesh's largest extent (about 3.8 cm on a shoe).
const MAX_CELL_FRACTION: f32 = 1.0 / 8.0;

/// The mesh's surface and its inside test, which measure how far a point stands proud of it.
pub(crate) struct Surface {
    shape: SharedShape,
    bvh: Bvh,
}

impl Surface {
    pub(crate) fn new(mesh: &TriMesh) -> Result<Self> {
        let shape = SharedShape::trimesh_with_flags(
            mesh.positions.clone(),
            mesh.triangles.clone(),
            TriMeshFlags::MERGE_DUPLICATE_VERTICES,
        )
        .map_err(|e| Error::invalid("mesh", format!("not a usable triangle mesh: {e}")))?;
        Ok(Surface {
            shape,
            bvh: Bvh::new(mesh),
        })
    }

    /// How far `p` lies outside the closed mesh, metres (0 inside it).
    pub(crate) fn proud(&self, p: Vec3) -> f32 {
        self.outside_distance(p).unwrap_or(0.0)
    }

    /// How far `p` lies from the mesh if it is outside it.
    pub(crate) fn outside_distance(&self, p: Vec3) -> Option<f32> {
        (!self.inside(p)).then(|| {
            self.shape
                .distance_to_point(&rapier3d::math::Pose::IDENTITY, p, false)
        })
    }

    /// Whether `p` is inside the closed mesh: rays in three skew directions, each counting its
    /// crossings, vote (a ray grazing an edge can miscount once).
    pub(crate) fn inside(&self, p: Vec3) -> bool {
        const DIRECTIONS: [Vec3; 3] = [
            Vec3::new(0.5773, 0.5774, 0.5776),
            Vec3::new(-0.6401, 0.3127, 0.7017),
            Vec3::new(0.2113, -0.8846, 0.4158),
        ];
        let odd = DIRECTIONS
            .iter()
            .filter(|&&dir| {
                let (mut origin, mut crossings) = (p, 0usize);
                // A closed mesh is crossed a bounded number of times; the cap guards a bad one.
                while crossings < 4096 {
                    let Some(hit) = self.bvh.intersect(origin, dir, f32::INFINITY) else {
                        break;
                    };
                    crossings += 1;
                    origin += dir * (hit.t + 1e-5);
                }
                crossings % 2 == 1
            })
            .count();
        odd >= 2
    }
}

/// The convex hull of `points`, checked: `None` when they span no volume (parry's
/// `convex_hull` panics on such input) or when parry's hull leaves a point outside. Its
/// quickhull works with absolute tolerances and left points of millimetre-sized cells outside
/// by up to 8 cm, so the points are centred and scaled to a unit box first, and merged on a
/// lattice of 1e-5 (then 1e-4) of their extent.
pub(crate) fn hull(points: &[Vec3]) -> Option<(Vec<Vec3>, Vec<[u32; 3]>)> {
    let (lo, hi) = points
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(*p), hi.max(*p))
        });
    let scale = (hi - lo).max_element();
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let centre = 0.5 * (lo + hi);
    let unit: Vec<Vec3> = points.iter().map(|p| (*p - centre) / scale).collect();
    [1e-5f32, 1e-4].into_iter().find_map(|lattice| {
        let mut seen = HashSet::new();
        let merged: Vec<Vec3> = unit
            .iter()
            .filter(|p| seen.insert((**p / lattice).round().as_ivec3()))
            .copied()
            .collect();
        let (vertices, faces) = rapier3d::parry::transformation::try_convex_hull(&merged).ok()?;
        let holds_all = faces.iter().all(|f| {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            let n = (b - a).cross(c - a).normalize_or_zero();
            unit.iter().all(|p| n.dot(*p - a) <= 2.0 * lattice)
        });
        (holds_all && faces.len() >= 4).then(|| {
            (
                vertices.iter().map(|v| centre + *v * scale).collect(),
                faces,
            )
        })
    })
}

/// Points on a convex hull's surface (none when `points` have no hull) where it stands furthest from what it encloses: face
/// centres (where a hull bridges a concavity), then edge midpoints and vertices.
pub(crate) fn hull_samples(points: &[Vec3]) -> Vec<Vec3> {
    let Some((vertices, faces)) = hull(points) else {
        return Vec::new();
    };
    let mut faces = faces;
    let area = |f: &[u32; 3]| {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        (b - a).cross(c - a).length_squared()
    };
    // Largest first: a face that bridges a concavity is large, and a failing hull fails early.
    faces.sort_by(|f, g| area(g).total_cmp(&area(f)));
    let mut samples = Vec::with_capacity(faces.len() * 4 + vertices.len());
    for f in &faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        samples.push((a + b + c) / 3.0);
    }
    for f in &faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        samples.extend([(a + b) / 2.0, (b + c) / 2.0, (c + a) / 2.0]);
    }
    samples.extend(vertices);
    samples
}

/// Whether `points` have a hull and it keeps within `tolerance` of the mesh at every sample.
fn keeps_within(surface: &Surface, points: &[Vec3], tolerance: f32) -> bool {
    let samples = hull_samples(points);
    !samples.is_empty() && samples.into_iter().all(|p| surface.proud(p) <= tolerance)
}

/// The part of `polygon` on the `keep` side of the plane `p[axis] = value`.
fn clip(polygon: &[Vec3], axis: usize, value: f32, below: bool) -> Vec<Vec3> {
    let side = |p: &Vec3| {
        if below {
            value - p[axis]
        } else {
            p[axis] - value
        }
    };
    let mut out = Vec::with_capacity(polygon.len() + 2);
    for (k, a) in polygon.iter().enumerate() {
        let b = &polygon[(k + 1) % polygon.len()];
        let (da, db) = (side(a), side(b));
        if da >= 0.0 {
            out.push(*a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            out.push(*a + (*b - *a) * (da / (da - db)));
        }
    }
    out
}

/// A triangle clipped to the box `[lo, hi]`: the vertices of the polygon left (none when the
/// triangle misses the box). Clipping against two planes in turn puts a vertex where the
/// triangle crosses the box edge between them, so the polygons of all triangles carry every
/// point where the surface crosses a cell edge.
fn clip_to_box(triangle: [Vec3; 3], lo: Vec3, hi: Vec3) -> Vec<Vec3> {
    let mut polygon = triangle.to_vec();
    for axis in 0..3 {
        polygon = clip(&polygon, axis, lo[axis], false);
        if polygon.is_empty() {
            break;
        }
        polygon = clip(&polygon, axis, hi[axis], true);
        if polygon.is_empty() {
            break;
        }
    }
    polygon
}

/// One octree cell and the triangles that may reach into it.
struct Cell {
    lo: Vec3,
    hi: Vec3,
    triangles: Vec<u32>,
}

/// A convex part: the points whose hull it is, and the box of the cells it came from.
struct Part {
    points: Vec<Vec3>,
    lo: Vec3,
    hi: Vec3,
}

/// Carve the closed `mesh` into convex parts within `tolerance` metres of its surface (where a
/// cell of the smallest size still stands further proud, it is kept as it is). Returns each
/// part's hull points. The parts' hulls do not overlap, so their volumes add up to the solid's
/// (plus what stands proud).
pub fn carve(mesh: &TriMesh, tolerance: f32) -> Result<Vec<Vec<[f32; 3]>>> {
    let (lo, hi) = mesh
        .bounds()
        .ok_or_else(|| Error::invalid("mesh", "has no triangles to decompose"))?;
    let surface = Surface::new(mesh)?;
    let size = (hi - lo).max_element().max(1e-6);
    let min_cell = size * MIN_CELL_FRACTION;
    let max_cell = size * MAX_CELL_FRACTION;
    let pad = Vec3::splat(1e-4 * size);
    let centre = 0.5 * (lo + hi);
    let mut level = vec![Cell {
        lo: centre - Vec3::splat(0.5 * size) - pad,
        hi: centre + Vec3::splat(0.5 * size) + pad,
        triangles: (0..mesh.triangles.len() as u32).collect(),
    }];
    let mut parts = Vec::new();
    while !level.is_empty() {
        let outcomes: Vec<Carved> = level
            .par_iter()
            .map(|cell| carve_cell(mesh, &surface, cell, tolerance, min_cell, max_cell))
            .collect();
        level = Vec::new();
        for outcome in outcomes {
            match outcome {
                Carved::Part(part) => parts.push(part),
                Carved::Split(children) => level.extend(children),
                Carved::Empty => {}
            }
        }
    }
    let parts = merge(parts, &surface, tolerance);
    if parts.is_empty() {
        return Err(Error::invalid("mesh", "encloses no volume to decompose"));
    }
    let shapes: Vec<Vec<Vec3>> = parts
        .par_iter()
        .map(|p| shape_vertices(&p.points))
        .collect();
    Ok(patch_uncovered(shapes, mesh)
        .into_iter()
        .map(|h| h.iter().map(|v| v.to_array()).collect())
        .collect())
}

/// What became of one cell.
enum Carved {
    Part(Part),
    Split(Vec<Cell>),
    Empty,
}

/// One cell: outside the solid, a part (its share's hull keeps within the tolerance, or the cell
/// is as small as cells get), or split in eight. Cells larger than `max_cell` are split without
/// looking: a share that large always bridges something on a shoe, and its hull is costly to
/// judge.
fn carve_cell(
    mesh: &TriMesh,
    surface: &Surface,
    cell: &Cell,
    tolerance: f32,
    min_cell: f32,
    max_cell: f32,
) -> Carved {
    let mut points = Vec::new();
    let mut reaching = Vec::new();
    for &t in &cell.triangles {
        let clipped = clip_to_box(mesh.corners(t as usize), cell.lo, cell.hi);
        if !clipped.is_empty() {
            reaching.push(t);
            points.extend(clipped);
        }
    }
    let extent = (cell.hi - cell.lo).max_element();
    if reaching.is_empty() {
        // Wholly inside or wholly outside the solid.
        return if surface.inside(0.5 * (cell.lo + cell.hi)) {
            Carved::Part(Part {
                points: corners(cell.lo, cell.hi).to_vec(),
                lo: cell.lo,
                hi: cell.hi,
            })
        } else {
            Carved::Empty
        };
    }
    if extent <= 1.01 * max_cell {
        points.extend(
            corners(cell.lo, cell.hi)
                .into_iter()
                .filter(|&c| surface.inside(c)),
        );
        let smallest = extent <= 1.01 * min_cell;
        if smallest || keeps_within(surface, &points, tolerance) {
            let part = hull_vertices(&points);
            // parry cannot make a polyhedron of every point set (a sliver, near-duplicate
            // points); such a share is split again, and dropped only at the smallest size.
            if SharedShape::convex_hull(&part).is_some() {
                return Carved::Part(Part {
                    points: part,
                    lo: cell.lo,
                    hi: cell.hi,
                });
            }
            if smallest {
                return Carved::Empty;
            }
        }
    }
    let mid = 0.5 * (cell.lo + cell.hi);
    Carved::Split(
        (0..8)
            .map(|octant| {
                let pick = |axis: usize| {
                    if octant >> axis & 1 == 0 {
                        (cell.lo[axis], mid[axis])
                    } else {
                        (mid[axis], cell.hi[axis])
                    }
                };
                let (x, y, z) = (pick(0), pick(1), pick(2));
                Cell {
                    lo: Vec3::new(x.0, y.0, z.0),
                    hi: Vec3::new(x.1, y.1, z.1),
                    triangles: reaching.clone(),
                }
            })
            .collect(),
    )
}

fn corners(lo: Vec3, hi: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|k| {
        Vec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// The exact hull's vertices (parts keep these, so that merging never loses a point).
fn hull_vertices(points: &[Vec3]) -> Vec<Vec3> {
    hull(points).map_or_else(|| points.to_vec(), |(vertices, _)| vertices)
}

/// How far a part's collision polyhedron may leave its exact hull's vertices outside, metres.
const SHAPE_SLACK: f32 = 3e-4;

/// The vertices to make a part's collision polyhedron from. parry's polyhedron merges adjacent
/// faces less than about 1.5° apart, and on a hull with closely spaced vertices (clipped
/// triangles meet cell faces in near-duplicate points) such merges chain across a curved patch
/// and drop the vertices inside it: the shape shrank by up to 7 mm inside the mesh. So the
/// vertices are thinned to the widest spacing (3 mm down to none) whose polyhedron still holds
/// every exact vertex to within [`SHAPE_SLACK`].
fn shape_vertices(exact: &[Vec3]) -> Vec<Vec3> {
    let centre = exact.iter().copied().sum::<Vec3>() / exact.len().max(1) as f32;
    let mut outermost = exact.to_vec();
    // The outermost first, so that the extremes survive.
    outermost.sort_by(|a, b| {
        b.distance_squared(centre)
            .total_cmp(&a.distance_squared(centre))
    });
    for spacing in [0.003f32, 0.002, 0.001, 0.0005] {
        let mut kept: Vec<Vec3> = Vec::with_capacity(outermost.len());
        for &v in &outermost {
            if kept
                .iter()
                .all(|k| k.distance_squared(v) >= spacing * spacing)
            {
                kept.push(v);
            }
        }
        if let Some(shape) = SharedShape::convex_hull(&kept) {
            let pose = rapier3d::math::Pose::IDENTITY;
            if exact
                .iter()
                .all(|&p| shape.distance_to_point(&pose, p, true) <= SHAPE_SLACK)
            {
                return kept;
            }
        }
    }
    exact.to_vec()
}

/// Whether two boxes touch or overlap.
fn touching(a: &Part, b: &Part) -> bool {
    const EPS: f32 = 1e-6;
    (0..3).all(|k| a.lo[k] <= b.hi[k] + EPS && b.lo[k] <= a.hi[k] + EPS)
}

/// Whether box `c` reaches into the interior of the box `[lo, hi]`.
fn reaches_into(c: &Part, lo: Vec3, hi: Vec3) -> bool {
    const EPS: f32 = 1e-6;
    (0..3).all(|k| c.lo[k] < hi[k] - EPS && lo[k] < c.hi[k] - EPS)
}

/// Merge touching parts two at a time while the merged hull keeps within `tolerance`, where no
/// other part reaches into the box around the pair: a hull lies in its box, so merged hulls
/// never overlap another part (their volumes add up, and so do their masses). Pairs that failed
/// are not tried again; repeat until nothing merges.
fn merge(parts: Vec<Part>, surface: &Surface, tolerance: f32) -> Vec<Part> {
    let mut parts: Vec<Option<Part>> = parts.into_iter().map(Some).collect();
    let mut failed: HashSet<(usize, usize)> = HashSet::new();
    loop {
        let live: Vec<usize> = (0..parts.len()).filter(|&k| parts[k].is_some()).collect();
        let part = |k: usize| parts[k].as_ref().expect("live part");
        let mut pairs = Vec::new();
        for (i, &a) in live.iter().enumerate() {
            for &b in &live[i + 1..] {
                if failed.contains(&(a, b)) || !touching(part(a), part(b)) {
                    continue;
                }
                let (lo, hi) = (part(a).lo.min(part(b).lo), part(a).hi.max(part(b).hi));
                if live
                    .iter()
                    .all(|&c| c == a || c == b || !reaches_into(part(c), lo, hi))
                {
                    pairs.push((a, b));
                }
            }
        }
        let mergeable: Vec<bool> = pairs
            .par_iter()
            .map(|&(a, b)| {
                let mut points = part(a).points.clone();
                points.extend_from_slice(&part(b).points);
                keeps_within(surface, &points, tolerance)
            })
            .collect();
        let mut used = vec![false; parts.len()];
        let mut merged_any = false;
        for (&(a, b), ok) in pairs.iter().zip(mergeable) {
            if !ok {
                failed.insert((a, b));
                continue;
            }
            if used[a] || used[b] {
                continue;
            }
            let (Some(pa), Some(pb)) = (parts[a].take(), parts[b].take()) else {
                continue;
            };
            let mut points = pa.points;
            points.extend(pb.points);
            // The merged part gets a new index, so that pairs that failed with either half are
            // tried again with the whole.
            parts.push(Some(Part {
                points: hull_vertices(&points),
                lo: pa.lo.min(pb.lo),
                hi: pa.hi.max(pb.hi),
            }));
            used.push(true);
            used[a] = true;
            used[b] = true;
            merged_any = true;
        }
        if !merged_any {
            return parts.into_iter().flatten().collect();
        }
    }
}

/// How far outside every part's polyhedron a mesh vertex may lie before it is patched, metres.
const PATCH_SLACK: f32 = 3e-4;

/// Half the side of the cube put around each patched vertex, metres.
const PATCH_HALF: f32 = 4e-4;

/// Parts for the mesh vertices that no part's polyhedron holds. The carving covers the solid in
/// exact arithmetic, but parry's polyhedron of a part whose vertices cannot be thinned enough
/// still merges nearly coplanar faces and loses a corner; each vertex left out gets a small hull
/// (the vertices of a 3 mm lattice cell, each with a 0.8 mm cube around it), so the compound
/// holds the whole mesh while standing under a millimetre further proud there. Parts parry
/// cannot make a polyhedron of at all are dropped, and their vertices patched the same way.
fn patch_uncovered(parts: Vec<Vec<Vec3>>, mesh: &TriMesh) -> Vec<Vec<Vec3>> {
    let pose = rapier3d::math::Pose::IDENTITY;
    let shaped: Vec<(Vec<Vec3>, SharedShape, Vec3, Vec3)> = parts
        .into_iter()
        .filter_map(|points| {
            let shape = SharedShape::convex_hull(&points)?;
            let (lo, hi) = points
                .iter()
                .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(*p), hi.max(*p))
                });
            Some((points, shape, lo, hi))
        })
        .collect();
    let uncovered: Vec<Vec3> = mesh
        .positions
        .par_iter()
        .copied()
        .filter(|&v| {
            !shaped.iter().any(|(_, shape, lo, hi)| {
                (v - *lo).min_element() >= -PATCH_SLACK
                    && (*hi - v).min_element() >= -PATCH_SLACK
                    && shape.distance_to_point(&pose, v, true) <= PATCH_SLACK
            })
        })
        .collect();
    let mut groups: std::collections::HashMap<glam::IVec3, Vec<Vec3>> =
        std::collections::HashMap::new();
    for v in uncovered {
        groups
            .entry((v / 0.003).floor().as_ivec3())
            .or_default()
            .push(v);
    }
    let mut out: Vec<Vec<Vec3>> = shaped.into_iter().map(|(points, ..)| points).collect();
    let mut keys: Vec<_> = groups.keys().copied().collect();
    keys.sort_by_key(|k| (k.x, k.y, k.z));
    for key in keys {
        let points: Vec<Vec3> = groups[&key]
            .iter()
            .flat_map(|&v| corners(v - Vec3::splat(PATCH_HALF), v + Vec3::splat(PATCH_HALF)))
            .collect();
        out.push(hull_vertices(&points));
    }
    out
}

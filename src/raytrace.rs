//! Ray tracing against object volumes: the paper's hit matrix H (N×M) and entry/exit depth
//! matrices Dmin, Dmax (N×M), computed in each object's own frame.

use glam::Vec3;

use crate::camera::Rays;
use crate::pose::Pose;
use crate::scene::{Scene, Volume};

/// What ray tracing needs of an object: its volume and the transform into its frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacedVolume {
    /// World frame to object frame.
    pub world_to_object: Pose,
    /// The bounding volume in the object frame.
    pub volume: Volume,
}

impl PlacedVolume {
    /// A volume at `object_to_world` (the object's pose).
    pub fn new(object_to_world: Pose, volume: Volume) -> Self {
        PlacedVolume {
            world_to_object: object_to_world.inverse(),
            volume,
        }
    }

    /// All volumes of a scene, in object order.
    pub fn of_scene(scene: &Scene) -> Vec<PlacedVolume> {
        scene
            .objects
            .iter()
            .map(|o| PlacedVolume::new(o.pose, o.volume))
            .collect()
    }

    /// Entry and exit depth of a world ray, clamped at the origin; `None` on a miss.
    pub fn intersect(&self, origin: Vec3, direction: Vec3) -> Option<(f32, f32)> {
        let o = self.world_to_object.transform_point(origin);
        let d = self.world_to_object.transform_vector(direction);
        match self.volume {
            Volume::Cuboid { half_extents } => ray_box(o, d, half_extents),
            Volume::Sphere { radius } => ray_sphere(o, d, radius),
        }
    }
}

/// Ray vs axis-aligned box centred at the origin (slab method), in the box frame.
/// Returns `(t_min, t_max)` with `t_min` clamped to 0, so an origin inside the box works.
/// Rays parallel to a face hit only when their origin lies within that slab; an interval of
/// zero length (a grazing touch of an edge or corner) counts as a miss.
pub fn ray_box(origin: Vec3, direction: Vec3, half_extents: Vec3) -> Option<(f32, f32)> {
    let mut t_near = 0.0f32;
    let mut t_far = f32::INFINITY;
    for axis in 0..3 {
        let (o, d, h) = (origin[axis], direction[axis], half_extents[axis]);
        if d == 0.0 {
            if o.abs() > h {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d;
        let (a, b) = ((-h - o) * inv, (h - o) * inv);
        t_near = t_near.max(a.min(b));
        t_far = t_far.min(a.max(b));
    }
    (t_far > t_near).then_some((t_near, t_far))
}

/// Ray vs sphere centred at the origin, in the sphere frame; same clamping and miss rules as
/// [`ray_box`]. `direction` need not be normalised.
pub fn ray_sphere(origin: Vec3, direction: Vec3, radius: f32) -> Option<(f32, f32)> {
    let a = direction.length_squared();
    if a == 0.0 {
        return None;
    }
    let b = origin.dot(direction);
    let c = origin.length_squared() - radius * radius;
    let discriminant = b * b - a * c;
    if discriminant <= 0.0 {
        return None;
    }
    let s = discriminant.sqrt();
    // The stable pair of roots: q/a and c/q with q = −(b + sign(b)·s).
    let q = -(b + s.copysign(b));
    let (r0, r1) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
    let (t0, t1) = (r0.min(r1), r0.max(r1));
    let t_near = t0.max(0.0);
    (t1 > t_near).then_some((t_near, t1))
}

/// The hit matrix H and depth matrices Dmin, Dmax for N rays against M volumes, row-major
/// (row = ray). Where `hit` is false both depths are 0.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RayHits {
    /// Rays (rows).
    pub num_rays: usize,
    /// Volumes (columns).
    pub num_volumes: usize,
    /// H: whether each ray meets each volume.
    pub hit: Vec<bool>,
    /// Dmin: depth along the ray where it enters the volume, 0 or more (metres for unit
    /// directions).
    pub t_min: Vec<f32>,
    /// Dmax: depth along the ray where it leaves the volume.
    pub t_max: Vec<f32>,
}

impl RayHits {
    fn index(&self, ray: usize, volume: usize) -> usize {
        ray * self.num_volumes + volume
    }

    /// Whether `ray` meets `volume`.
    pub fn is_hit(&self, ray: usize, volume: usize) -> bool {
        self.hit[self.index(ray, volume)]
    }

    /// `(t_min, t_max)` of a hit, `None` on a miss.
    pub fn interval(&self, ray: usize, volume: usize) -> Option<(f32, f32)> {
        let i = self.index(ray, volume);
        self.hit[i].then(|| (self.t_min[i], self.t_max[i]))
    }

    /// Whether a ray hits any volume.
    pub fn ray_hits_any(&self, ray: usize) -> bool {
        let row = ray * self.num_volumes;
        self.hit[row..row + self.num_volumes].iter().any(|&h| h)
    }

    /// Indices of rays that hit at least one volume: the paper's pruning step.
    pub fn hit_rays(&self) -> Vec<usize> {
        (0..self.num_rays)
            .filter(|&r| self.ray_hits_any(r))
            .collect()
    }

    /// The rows for `rays`, in that order (pruned matrices).
    pub fn select_rays(&self, rays: &[usize]) -> RayHits {
        let m = self.num_volumes;
        let rows = |v: &[f32]| -> Vec<f32> {
            rays.iter()
                .flat_map(|&r| v[r * m..(r + 1) * m].iter().copied())
                .collect()
        };
        RayHits {
            num_rays: rays.len(),
            num_volumes: m,
            hit: rays
                .iter()
                .flat_map(|&r| self.hit[r * m..(r + 1) * m].iter().copied())
                .collect(),
            t_min: rows(&self.t_min),
            t_max: rows(&self.t_max),
        }
    }
}

/// Intersect every ray with every volume.
pub fn ray_volume_intersect(rays: &Rays, volumes: &[PlacedVolume]) -> RayHits {
    let m = volumes.len();
    let mut hits = RayHits {
        num_rays: rays.len(),
        num_volumes: m,
        hit: vec![false; rays.len() * m],
        t_min: vec![0.0; rays.len() * m],
        t_max: vec![0.0; rays.len() * m],
    };
    for (r, (&o, &d)) in rays.origins.iter().zip(&rays.directions).enumerate() {
        for (v, volume) in volumes.iter().enumerate() {
            if let Some((t0, t1)) = volume.intersect(o, d) {
                let i = r * m + v;
                hits.hit[i] = true;
                hits.t_min[i] = t0;
                hits.t_max[i] = t1;
            }
        }
    }
    hits
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use glam::Quat;

    fn random_pose(rng: &mut Rng) -> Pose {
        let q = Quat::from_xyzw(rng.normal(), rng.normal(), rng.normal(), rng.normal()).normalize();
        let t = Vec3::new(
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.5, 0.5),
        );
        Pose::new(q, t).unwrap()
    }

    fn random_direction(rng: &mut Rng) -> Vec3 {
        Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize()
    }

    /// First and last depth at which fine steps along the ray are inside the volume.
    fn oracle(
        volume: &PlacedVolume,
        o: Vec3,
        d: Vec3,
        step: f32,
        t_end: f32,
    ) -> Option<(f32, f32)> {
        let mut first = None;
        let mut last = None;
        let steps = (t_end / step) as usize;
        for i in 0..=steps {
            let t = i as f32 * step;
            let p = volume.world_to_object.transform_point(o + t * d);
            if volume.volume.contains(p) {
                first.get_or_insert(t);
                last = Some(t);
            }
        }
        first.zip(last)
    }

    fn check_against_oracle(volume: &PlacedVolume, o: Vec3, d: Vec3) {
        let step = 2e-3;
        let got = volume.intersect(o, d);
        let want = oracle(volume, o, d, step, 4.0);
        match (got, want) {
            (Some((a, b)), Some((wa, wb))) => {
                assert!(a >= 0.0 && b > a);
                assert!(
                    (a - wa).abs() <= step * 1.01,
                    "t_min {a} vs oracle {wa} for {volume:?} o={o} d={d}"
                );
                assert!(
                    (b - wb).abs() <= step * 1.01,
                    "t_max {b} vs oracle {wb} for {volume:?} o={o} d={d}"
                );
            }
            (Some((a, b)), None) => assert!(
                b - a < 2.0 * step,
                "hit of length {} missed by the oracle",
                b - a
            ),
            (None, Some((wa, wb))) => {
                assert!(wb - wa < 2.0 * step, "missed a chord of length {}", wb - wa)
            }
            (None, None) => {}
        }
    }

    #[test]
    fn boxes_and_spheres_match_a_point_stepping_oracle() {
        let mut rng = Rng::new(7);
        let mut hits = 0;
        let mut inside = 0;
        for case in 0..3000 {
            let volume = if case % 2 == 0 {
                Volume::cuboid(Vec3::new(
                    rng.uniform(0.02, 0.4),
                    rng.uniform(0.02, 0.4),
                    rng.uniform(0.02, 0.4),
                ))
                .unwrap()
            } else {
                Volume::sphere(rng.uniform(0.02, 0.4)).unwrap()
            };
            let placed = PlacedVolume::new(random_pose(&mut rng), volume);
            let object_to_world = placed.world_to_object.inverse();
            // A third of the origins start inside the volume, the rest around it.
            let o = if case % 3 == 0 {
                let h = volume.bounding_half_extents() * 0.9;
                let local = Vec3::new(
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                ) * h;
                let local = if volume.contains(local) {
                    local
                } else {
                    Vec3::ZERO
                };
                inside += 1;
                object_to_world.transform_point(local)
            } else {
                Vec3::new(
                    rng.uniform(-1.5, 1.5),
                    rng.uniform(-1.5, 1.5),
                    rng.uniform(-1.5, 1.5),
                )
            };
            // Aim roughly at the object half the time so that many rays hit.
            let d = if case % 2 == 1 {
                random_direction(&mut rng)
            } else {
                let target = object_to_world.transform_point(
                    volume.bounding_half_extents()
                        * Vec3::new(
                            rng.uniform(-1.2, 1.2),
                            rng.uniform(-1.2, 1.2),
                            rng.uniform(-1.2, 1.2),
                        ),
                );
                (target - o).normalize_or(Vec3::X)
            };
            if placed.intersect(o, d).is_some() {
                hits += 1;
            }
            check_against_oracle(&placed, o, d);
        }
        assert!(
            hits > 1000,
            "too few hits ({hits}) to exercise the intersection"
        );
        assert!(inside > 900);
    }

    #[test]
    fn axis_parallel_rays_in_the_object_frame() {
        let mut rng = Rng::new(11);
        let half = Vec3::new(0.1, 0.2, 0.3);
        let placed = PlacedVolume::new(random_pose(&mut rng), Volume::cuboid(half).unwrap());
        let to_world = placed.world_to_object.inverse();
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let mut d = Vec3::ZERO;
                d[axis] = sign;
                for _ in 0..200 {
                    let mut local = Vec3::new(
                        rng.uniform(-0.4, 0.4),
                        rng.uniform(-0.4, 0.4),
                        rng.uniform(-0.4, 0.4),
                    );
                    local[axis] = -sign * 1.0;
                    let o = to_world.transform_point(local);
                    check_against_oracle(&placed, o, to_world.transform_vector(d));
                    // Exactly axis-parallel in the box frame, including origins on a face plane.
                    let on_face = {
                        let mut p = local;
                        let other = (axis + 1) % 3;
                        p[other] = half[other];
                        p
                    };
                    for start in [local, on_face] {
                        let got = ray_box(start, d, half);
                        let inside_slabs = (0..3)
                            .filter(|&a| a != axis)
                            .all(|a| start[a].abs() <= half[a]);
                        assert_eq!(got.is_some(), inside_slabs, "start {start} dir {d}");
                        if let Some((t0, t1)) = got {
                            assert!(
                                (t0 - (1.0 - half[axis])).abs() < 1e-5
                                    && (t1 - (1.0 + half[axis])).abs() < 1e-5
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn grazing_and_degenerate_rays_do_not_produce_nan() {
        let half = Vec3::splat(0.5);
        // Along an edge line: zero-width slab intersection in two axes.
        let r = ray_box(Vec3::new(0.5, 0.5, -2.0), Vec3::Z, half);
        assert!(r.is_none_or(|(a, b)| a.is_finite() && b.is_finite()));
        // Touching a corner only: at most a vanishing interval, never NaN.
        let d = Vec3::new(1.0, -1.0, 0.0).normalize();
        let r = ray_box(Vec3::new(-0.5, 1.5, 0.5), d, half);
        assert!(r.is_none_or(|(a, b)| b - a < 1e-5), "{r:?}");
        // Tangent to a sphere: a miss. Zero direction: a miss.
        assert_eq!(ray_sphere(Vec3::new(-2.0, 1.0, 0.0), Vec3::X, 1.0), None);
        assert_eq!(ray_sphere(Vec3::ZERO, Vec3::ZERO, 1.0), None);
        // Volume entirely behind the origin: a miss.
        assert_eq!(ray_box(Vec3::new(0.0, 0.0, 2.0), Vec3::Z, half), None);
        assert_eq!(ray_sphere(Vec3::new(0.0, 0.0, 2.0), Vec3::Z, 1.0), None);
        // Origin inside: entry clamped to 0.
        assert_eq!(ray_box(Vec3::ZERO, Vec3::X, half), Some((0.0, 0.5)));
        let (a, b) = ray_sphere(Vec3::ZERO, Vec3::X, 1.0).unwrap();
        assert_eq!(a, 0.0);
        assert!((b - 1.0).abs() < 1e-6);
    }

    #[test]
    fn hit_matrices_and_pruning() {
        let volumes = [
            PlacedVolume::new(Pose::IDENTITY, Volume::cuboid(Vec3::splat(0.1)).unwrap()),
            PlacedVolume::new(
                Pose::from_translation(Vec3::new(0.0, 0.0, -0.5)).unwrap(),
                Volume::sphere(0.1).unwrap(),
            ),
        ];
        let rays = Rays {
            origins: vec![
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(1.0, 1.0, 1.0),
                Vec3::new(0.05, 0.0, 1.0),
            ],
            directions: vec![-Vec3::Z, -Vec3::Z, -Vec3::Z],
        };
        let hits = ray_volume_intersect(&rays, &volumes);
        assert_eq!(hits.hit, vec![true, true, false, false, true, true]);
        assert_eq!(hits.interval(0, 0), Some((0.9, 1.1)));
        let (a, b) = hits.interval(0, 1).unwrap();
        assert!((a - 1.4).abs() < 1e-6 && (b - 1.6).abs() < 1e-6);
        assert_eq!(hits.hit_rays(), vec![0, 2]);
        let pruned = hits.select_rays(&hits.hit_rays());
        assert_eq!(pruned.num_rays, 2);
        assert_eq!(pruned.interval(1, 0), hits.interval(2, 0));
        assert_eq!(pruned.interval(1, 1), hits.interval(2, 1));
        assert_eq!(pruned.t_min[2..], hits.t_min[4..]);
    }
}

//! Closed meshes of simple shapes (URDF visuals, tests).

use glam::Vec3;

use super::TriMesh;

/// A latitude–longitude sphere, outward-wound, with shared poles so it is watertight. The
/// radius must be finite and positive: callers check sizes where they enter (URDF readers
/// through [`crate::urdf::check_numbers`]).
pub fn uv_sphere(radius: f32, segments: usize) -> TriMesh {
    let (rings, sectors) = (segments.max(3), 2 * segments.max(3));
    let mut positions = vec![Vec3::new(0.0, 0.0, radius)];
    for r in 1..rings {
        let theta = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..sectors {
            let phi = std::f32::consts::TAU * s as f32 / sectors as f32;
            positions.push(
                radius
                    * Vec3::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ),
            );
        }
    }
    positions.push(Vec3::new(0.0, 0.0, -radius));
    let south = (positions.len() - 1) as u32;
    let at = |r: usize, s: usize| (1 + (r - 1) * sectors + s % sectors) as u32;
    let mut triangles = Vec::new();
    for s in 0..sectors {
        triangles.push([0, at(1, s), at(1, s + 1)]);
        triangles.push([south, at(rings - 1, s + 1), at(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..sectors {
            let (a, b, c, d) = (at(r, s), at(r, s + 1), at(r + 1, s), at(r + 1, s + 1));
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// A closed cylinder along z, centred at the origin. Radius and length must be finite and
/// positive (a negative length turns it inside out), as the URDF readers check.
pub fn cylinder(radius: f32, length: f32, segments: usize) -> TriMesh {
    let n = segments.max(3);
    let h = length / 2.0;
    let mut positions = vec![Vec3::new(0.0, 0.0, h), Vec3::new(0.0, 0.0, -h)];
    for s in 0..n {
        let phi = std::f32::consts::TAU * s as f32 / n as f32;
        let (x, y) = (radius * phi.cos(), radius * phi.sin());
        positions.push(Vec3::new(x, y, h));
        positions.push(Vec3::new(x, y, -h));
    }
    let top = |s: usize| (2 + 2 * (s % n)) as u32;
    let bottom = |s: usize| (3 + 2 * (s % n)) as u32;
    let mut triangles = Vec::new();
    for s in 0..n {
        triangles.push([0, top(s), top(s + 1)]);
        triangles.push([1, bottom(s + 1), bottom(s)]);
        triangles.push([top(s), bottom(s), bottom(s + 1)]);
        triangles.push([top(s), bottom(s + 1), top(s + 1)]);
    }
    TriMesh::new(positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_outward_and_sized() {
        let s = uv_sphere(0.5, 24);
        assert!(s.is_watertight());
        let exact = 4.0 / 3.0 * std::f32::consts::PI * 0.125;
        assert!((s.volume() - exact).abs() / exact < 0.02);
        let c = cylinder(0.2, 1.0, 48);
        assert!(c.is_watertight());
        let exact = std::f32::consts::PI * 0.04;
        assert!((c.volume() - exact).abs() / exact < 0.01);
    }
}

//! Renders of analytic fields against values derived by hand.

use glam::{Quat, Vec3};

use super::*;
use crate::field::solid::SolidField;
use crate::pose::Pose;
use crate::raytrace::ray_box;
use crate::rng::Rng;
use crate::scene::Volume;

const BG: [f32; 3] = [0.2, 0.4, 0.6];

/// Continuous expected depth of a ray through constant density σ over [a, a + L],
/// conditioned on termination: a + 1/σ − L·e^{−σL} / (1 − e^{−σL}).
fn expected_depth(a: f32, length: f32, sigma: f32) -> f32 {
    let e = (-sigma * length).exp();
    a + 1.0 / sigma - length * e / (1.0 - e)
}

#[test]
fn constant_density_box_gives_the_closed_form() {
    let sigma = 12.0;
    let color = [0.9, 0.1, 0.3];
    let half = Vec3::new(0.1, 0.2, 0.3);
    let volume = Volume::cuboid(half).unwrap();
    let field = SolidField::flat(&[(volume, color)], sigma);

    // Axis-aligned ray down through the box: the chord is 2·h_z = 0.6 by hand.
    let placed = [PlacedVolume::new(Pose::IDENTITY, volume)];
    let rays = Rays {
        origins: vec![Vec3::new(0.03, -0.05, 1.0)],
        directions: vec![-Vec3::Z],
    };
    let out = render_rays_serial(&placed, &field, &rays, BG, 64)[0];
    let length = 0.6;
    let opacity = 1.0 - (-sigma * length).exp();
    assert!(
        (out.opacity - opacity).abs() < 1e-5,
        "{} vs {opacity}",
        out.opacity
    );
    for k in 0..3 {
        let want = color[k] * opacity + BG[k] * (1.0 - opacity);
        assert!((out.rgb[k] - want).abs() < 1e-5);
    }
    let delta = length / 64.0;
    let depth = expected_depth(0.7, length, sigma);
    assert!(
        (out.depth - depth).abs() < delta / 2.0,
        "{} vs {depth}",
        out.depth
    );

    // Random rays through a rotated, translated box: same formulas with the traced chord.
    let pose = Pose::new(
        Quat::from_euler(glam::EulerRot::ZYX, 0.4, -0.7, 1.2),
        Vec3::new(0.1, -0.2, 0.05),
    )
    .unwrap();
    let placed = [PlacedVolume::new(pose, volume)];
    let mut rng = Rng::new(4);
    let mut checked = 0;
    for _ in 0..400 {
        let o = Vec3::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 1.2);
        let target = pose.translation()
            + Vec3::new(
                rng.uniform(-0.2, 0.2),
                rng.uniform(-0.2, 0.2),
                rng.uniform(-0.2, 0.2),
            );
        let d = (target - o).normalize();
        let local = placed[0].world_to_object;
        let Some((a, b)) = ray_box(local.transform_point(o), local.transform_vector(d), half)
        else {
            continue;
        };
        let rays = Rays {
            origins: vec![o],
            directions: vec![d],
        };
        let out = render_rays_serial(&placed, &field, &rays, BG, 64)[0];
        let length = b - a;
        let opacity = 1.0 - (-sigma * length).exp();
        assert!((out.opacity - opacity).abs() < 1e-5);
        assert!((out.rgb[1] - (color[1] * opacity + BG[1] * (1.0 - opacity))).abs() < 1e-5);
        assert!((out.depth - expected_depth(a, length, sigma)).abs() < length / 128.0 + 1e-6);
        checked += 1;
    }
    assert!(checked > 200);
}

#[test]
fn overlapping_volumes_add_their_optical_depths() {
    let sigma = 5.0;
    let a = Volume::cuboid(Vec3::splat(0.2)).unwrap();
    let b = Volume::cuboid(Vec3::new(0.2, 0.2, 0.1)).unwrap();
    let field = SolidField::flat(&[(a, [1.0, 0.0, 0.0]), (b, [1.0, 0.0, 0.0])], sigma);
    // Box b spans z ∈ [−0.05, 0.15], inside a's z ∈ [−0.2, 0.2]: chords 0.4 and 0.2.
    let placed = [
        PlacedVolume::new(Pose::IDENTITY, a),
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.0, 0.0, 0.05)).unwrap(),
            b,
        ),
    ];
    let rays = Rays {
        origins: vec![Vec3::new(0.0, 0.0, 1.0)],
        directions: vec![-Vec3::Z],
    };
    let out = render_rays_serial(&placed, &field, &rays, BG, 64)[0];
    let opacity = 1.0 - (-sigma * 0.6f32).exp();
    assert!(
        (out.opacity - opacity).abs() < 1e-5,
        "{} vs {opacity}",
        out.opacity
    );
}

#[test]
fn the_nearer_object_occludes_the_farther() {
    let red = [1.0, 0.0, 0.0];
    let blue = [0.0, 0.0, 1.0];
    let v = Volume::cuboid(Vec3::splat(0.1)).unwrap();
    let field = SolidField::flat(&[(v, blue), (v, red)], 200.0);
    let placed = [
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.0, 0.0, -0.5)).unwrap(),
            v,
        ),
        PlacedVolume::new(Pose::IDENTITY, v),
    ];
    let rays = Rays {
        origins: vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0)],
        directions: vec![-Vec3::Z, Vec3::Z],
    };
    let out = render_rays_serial(&placed, &field, &rays, BG, 64);
    assert!(
        out[0].rgb[0] > 0.99 && out[0].rgb[2] < 0.01,
        "from above: red in front {:?}",
        out[0]
    );
    assert!(
        out[1].rgb[2] > 0.99 && out[1].rgb[0] < 0.01,
        "from below: blue in front {:?}",
        out[1]
    );
    assert!((out[0].depth - 0.9).abs() < 0.01 && (out[1].depth - 0.4).abs() < 0.01);
}

#[test]
fn chunked_parallel_rendering_equals_one_batch() {
    let v = Volume::sphere(0.3).unwrap();
    let field = SolidField::flat(&[(v, [0.5, 0.5, 0.5])], 3.0);
    let placed = [PlacedVolume::new(Pose::IDENTITY, v)];
    let k = crate::camera::Intrinsics::from_fov_x(37, 23, 0.9).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.0, -1.5, 0.4), Vec3::ZERO, Vec3::Z).unwrap();
    let rays = camera.rays();
    let one = render_rays_serial(&placed, &field, &rays, BG, 16);
    let options = RenderOptions {
        samples_per_ray: 16,
        chunk_rays: 7,
        ..RenderOptions::default()
    };
    let counted = std::sync::atomic::AtomicUsize::new(0);
    let many = render_rays(&placed, &field, &rays, BG, &options, &|n| {
        counted.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    });
    assert_eq!(one, many);
    assert_eq!(counted.into_inner(), rays.len());
    assert!(one.iter().any(|c| c.opacity > 0.5) && one.iter().any(|c| c.opacity == 0.0));
}

/// Two dense boxes, one floating above the other, lit from straight above.
fn stacked_boxes() -> (Vec<PlacedVolume>, SolidField) {
    let lower = Volume::cuboid(Vec3::new(0.1, 0.1, 0.05)).unwrap();
    let upper = Volume::cuboid(Vec3::new(0.04, 0.04, 0.02)).unwrap();
    let volumes = vec![
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.0, 0.0, 0.05)).unwrap(),
            lower,
        ),
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.0, 0.0, 0.3)).unwrap(),
            upper,
        ),
    ];
    // Flat colours (no shading of their own) and opaque within a millimetre or so.
    let field = SolidField::flat(
        &[(lower, [0.8, 0.8, 0.8]), (upper, [0.2, 0.5, 0.9])],
        3000.0,
    );
    (volumes, field)
}

fn shadows(ground: Option<crate::data::groundtruth::Ground>) -> shadow::Shadows {
    shadow::Shadows {
        lighting: crate::data::groundtruth::Lighting {
            to_light: Vec3::Z,
            ambient: 0.25,
        },
        ground,
    }
}

#[test]
fn an_object_shadows_the_one_below_it_and_nothing_else() {
    let (volumes, field) = stacked_boxes();
    // Straight down onto the lower box's top: under the upper box (shadowed), beside it (lit).
    let rays = Rays {
        origins: vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.08, 0.08, 1.0)],
        directions: vec![-Vec3::Z; 2],
    };
    let plain = render_rays(
        &volumes,
        &field,
        &rays,
        BG,
        &RenderOptions::default(),
        &|_| {},
    );
    let options = RenderOptions {
        shadows: Some(shadows(None)),
        ..RenderOptions::default()
    };
    let shaded = render_rays(&volumes, &field, &rays, BG, &options, &|_| {});
    let same = |a: &RayColor, b: &RayColor| (0..3).all(|k| (a.rgb[k] - b.rgb[k]).abs() < 1e-6);
    // The first ray ends on the upper box, whose way to the light is clear: unchanged.
    assert!(
        same(&plain[0], &shaded[0]),
        "{:?} vs {:?}",
        plain[0],
        shaded[0]
    );
    // A ray that sees the lower box's top under the upper box, from the side.
    let side = Rays {
        origins: vec![Vec3::new(0.0, -0.5, 0.2)],
        directions: vec![(Vec3::new(0.0, 0.0, 0.1) - Vec3::new(0.0, -0.5, 0.2)).normalize()],
    };
    let plain_side = render_rays(
        &volumes,
        &field,
        &side,
        BG,
        &RenderOptions::default(),
        &|_| {},
    );
    let shaded_side = render_rays(&volumes, &field, &side, BG, &options, &|_| {});
    assert!(plain_side[0].opacity > 0.99);
    for k in 0..3 {
        // Only ambient light reaches it: a quarter of its colour.
        let want = plain_side[0].rgb[k] * 0.25;
        assert!(
            (shaded_side[0].rgb[k] - want).abs() < 0.01,
            "{:?} vs {want}",
            shaded_side[0].rgb
        );
    }
    // Beside the upper box's shadow the lower box is fully lit: unchanged.
    assert!(
        same(&plain[1], &shaded[1]),
        "{:?} vs {:?}",
        plain[1],
        shaded[1]
    );
}

#[test]
fn objects_cast_shadows_on_the_table() {
    let (volumes, field) = stacked_boxes();
    let ground = crate::data::groundtruth::Ground {
        height: 0.0,
        color: [0.6, 0.6, 0.6],
    };
    let options = RenderOptions {
        shadows: Some(shadows(Some(ground))),
        ..RenderOptions::default()
    };
    // Down onto the table far from the boxes, and at a slant onto the table just beside the
    // lower box (lit), and a ray that misses the table (up into the sky).
    let rays = Rays {
        origins: vec![
            Vec3::new(0.5, 0.5, 1.0),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::ZERO + Vec3::Z,
        ],
        directions: vec![-Vec3::Z, -Vec3::Z, Vec3::Z],
    };
    let out = render_rays(&volumes, &field, &rays, BG, &options, &|_| {});
    // Open table: fully lit (light from straight above, Lambert 1).
    for k in 0..3 {
        assert!((out[0].rgb[k] - 0.6).abs() < 1e-5, "{:?}", out[0].rgb);
    }
    // The sky ray keeps the background.
    assert_eq!(out[2].rgb, BG);
    // Table points: in the open, and under the boxes.
    let table_point = [Vec3::new(0.3, 0.0, 0.0), Vec3::new(0.05, 0.0, 0.0)];
    let light =
        shadow::transmittance_to_light(&volumes, &field, &table_point, Vec3::Z, &|_, _| false, 64);
    assert!(light[0] > 0.999 && light[1] < 1e-3, "{light:?}");
}

#[test]
fn solid_boxes_hide_what_is_behind_them_and_share_the_shadows() {
    use super::scenery::SolidBox;
    let (volumes, field) = stacked_boxes();
    let ground = crate::data::groundtruth::Ground {
        height: 0.0,
        color: [0.6, 0.6, 0.6],
    };
    let solid = |centre: Vec3, half: Vec3| SolidBox {
        pose: Pose::from_translation(centre).unwrap(),
        half_extents: half,
        color: [0.1, 0.9, 0.3],
    };
    // A slab between the two neural boxes, and a shelf floating over the open table.
    let slab = solid(Vec3::new(0.0, 0.0, 0.14), Vec3::new(0.06, 0.06, 0.02));
    let shelf = solid(Vec3::new(0.5, 0.5, 0.3), Vec3::new(0.05, 0.05, 0.01));
    // Dense: a terminated ray lets a box behind it show through by up to the threshold.
    let lit = RenderOptions {
        shadows: Some(shadows(Some(ground))),
        ..RenderOptions::dense()
    };
    let with_boxes = RenderOptions {
        scenery: vec![slab, shelf],
        ..lit.clone()
    };
    let onto = |from: Vec3, to: Vec3| (from, (to - from).normalize());
    let views = [
        // 0: down onto the upper box, in front of the slab.
        onto(Vec3::new(0.0, 0.0, 1.0), Vec3::ZERO),
        // 1: down onto the slab's top beside the upper box: lit from above, albedo.
        onto(Vec3::new(0.05, 0.0, 1.0), Vec3::new(0.05, 0.0, 0.0)),
        // 2: slanting onto the slab's top under the upper box: in its shadow.
        onto(Vec3::new(0.0, -0.5, 0.5), Vec3::new(0.0, 0.0, 0.16)),
        // 3: slanting under the shelf onto the table in its shadow.
        onto(Vec3::new(0.0, 0.5, 0.5), Vec3::new(0.5, 0.5, 0.0)),
        // 4: the lower box's side, which the slab does not cover.
        onto(Vec3::new(-1.0, 0.0, 0.05), Vec3::new(0.0, 0.0, 0.05)),
    ];
    let rays = Rays {
        origins: views.iter().map(|v| v.0).collect(),
        directions: views.iter().map(|v| v.1).collect(),
    };
    let without = render_rays(&volumes, &field, &rays, BG, &lit, &|_| {});
    let with = render_rays(&volumes, &field, &rays, BG, &with_boxes, &|_| {});
    let close = |a: [f32; 3], b: [f32; 3], tol: f32| (0..3).all(|k| (a[k] - b[k]).abs() < tol);
    let albedo = slab.color;
    // Objects in front of a box are unchanged, and keep their depth and opacity.
    assert!(close(with[0].rgb, without[0].rgb, 1e-6), "{:?}", with[0]);
    assert_eq!(
        (with[0].depth, with[0].opacity),
        (without[0].depth, without[0].opacity)
    );
    assert!(close(with[4].rgb, without[4].rgb, 1e-6), "{:?}", with[4]);
    // A lit box face shows its albedo: no table or background through it.
    assert!(close(with[1].rgb, albedo, 1e-4), "{:?}", with[1].rgb);
    // The upper box shadows the slab: ambient only (a quarter).
    assert!(
        close(with[2].rgb, albedo.map(|c| c * 0.25), 0.01),
        "{:?}",
        with[2].rgb
    );
    // The shelf shadows the table: a quarter of its 0.6, where it was fully lit.
    assert!(
        close(without[3].rgb, [0.6; 3], 1e-4),
        "{:?}",
        without[3].rgb
    );
    assert!(close(with[3].rgb, [0.15; 3], 1e-4), "{:?}", with[3].rgb);
}

use glam::{Quat, Vec3};

use super::reference;
use super::*;
use crate::camera::Intrinsics;
use crate::data::groundtruth::{Ground, Lighting};
use crate::field::cpu::CpuDecoder;
use crate::field::params::FieldConfig;
use crate::render::{RenderOptions, render_image};
use crate::rng::Rng;
use crate::scene::NeuralObject;

/// A small decoder (fast in debug builds) whose fields are dense enough to be seen.
fn decoder() -> DecoderParams {
    let config = FieldConfig {
        latent_dim: 8,
        position_frequencies: 3,
        direction_frequencies: 2,
        hidden: 16,
        color_hidden: 8,
        grasp_hidden: 8,
    };
    let mut params = DecoderParams::init(config, 7).unwrap();
    params.density.bias[0] = 12.0;
    params
}

/// Three overlapping objects: a box, a rotated box and a sphere.
fn three_objects() -> Scene {
    let mut rng = Rng::new(5);
    let mut latent = || (0..8).map(|_| rng.uniform(-1.0, 1.0)).collect::<Vec<f32>>();
    let objects = vec![
        NeuralObject::new(
            "box",
            Pose::from_translation(Vec3::new(-0.1, 0.0, 0.1)).unwrap(),
            Volume::cuboid(Vec3::new(0.08, 0.12, 0.1)).unwrap(),
            latent(),
        )
        .unwrap(),
        NeuralObject::new(
            "turned",
            Pose::new(
                Quat::from_rotation_z(0.6) * Quat::from_rotation_x(0.3),
                Vec3::new(0.05, 0.05, 0.12),
            )
            .unwrap(),
            Volume::cuboid(Vec3::new(0.1, 0.06, 0.08)).unwrap(),
            latent(),
        )
        .unwrap(),
        NeuralObject::new(
            "ball",
            Pose::from_translation(Vec3::new(0.1, -0.1, 0.08)).unwrap(),
            Volume::sphere(0.08).unwrap(),
            latent(),
        )
        .unwrap(),
    ];
    Scene::new([1.0, 1.0, 1.0], objects).unwrap()
}

fn camera(size: u32) -> Camera {
    Camera::look_at(
        Intrinsics::from_fov_x(size, size, 0.9).unwrap(),
        Vec3::new(0.4, -0.35, 0.35),
        Vec3::new(0.0, 0.0, 0.08),
        Vec3::Z,
    )
    .unwrap()
}

fn shadows() -> Shadows {
    Shadows {
        lighting: Lighting::default(),
        ground: Some(Ground {
            height: 0.0,
            color: [0.6, 0.5, 0.4],
        }),
    }
}

#[test]
fn offsets_cover_the_radiance_decoder_once() {
    let params = DecoderParams::init(FieldConfig::default(), 1).unwrap();
    let packed = PackedDecoder::new(&params);
    let o = packed.offsets();
    let latent_rows = params.config.latent_dim * params.config.hidden;
    let bias1 = params.config.hidden;
    // Ψ less layer 1's latent rows and bias (they live per object).
    assert_eq!(o.len, params.radiance_params() - latent_rows - bias1);
    assert_eq!(packed.weights.len(), o.len);
    assert_eq!(packed.weights[o.b_density], params.density.bias[0]);
    assert_eq!(&packed.weights[o.bc2..o.len], &params.color[1].bias[..]);
    let h = params.config.hidden;
    assert_eq!(
        &packed.weights[o.wc1_direction..o.bc1],
        params.color[0].weight_rows(h..h + params.config.direction_features())
    );
}

#[test]
fn packed_objects_transform_like_their_poses() {
    let scene = three_objects();
    let o = &scene.objects[1];
    let packed = PackedObject::new(o.pose, o.volume);
    let to_object = o.pose.inverse();
    let p = Vec3::new(0.3, -0.2, 0.7);
    assert!((packed.transform_point(p) - to_object.transform_point(p)).length() < 1e-6);
    assert!((packed.transform_vector(p) - to_object.transform_vector(p)).length() < 1e-6);
    let ball = PackedObject::new(scene.objects[2].pose, scene.objects[2].volume);
    assert_eq!(ball.shape, Vec4::new(0.08, 0.08, 0.08, SHAPE_SPHERE));
}

#[test]
fn too_many_objects_or_a_wrong_latent_are_refused() {
    let params = decoder();
    let mut scene = three_objects();
    let one = scene.objects[0].clone();
    scene.objects = vec![one; MAX_OBJECTS + 1];
    let err = PackedScene::new(&scene, &params, &camera(8), 16, None).unwrap_err();
    assert!(err.to_string().contains("at most 16 objects"), "{err}");
    let mut scene = three_objects();
    scene.objects[0].latent.pop();
    assert!(PackedScene::new(&scene, &params, &camera(8), 16, None).is_err());
}

/// What the reference is held against the CPU renderer on: decoder, scene, camera, samples.
fn reference_case() -> (DecoderParams, Scene, Camera, usize) {
    (decoder(), three_objects(), camera(20), 24)
}

/// The shader's algorithm, run in Rust on the packed arrays, gives the CPU renderer's image.
fn assert_reference_matches_cpu(shadows: Option<Shadows>) {
    let (params, scene, camera, samples) = reference_case();
    let cpu_decoder = CpuDecoder::new(&params);
    let field = cpu_decoder.for_scene(&scene).unwrap();
    let options = RenderOptions {
        samples_per_ray: samples,
        shadows,
        ..RenderOptions::default()
    };
    let cpu = render_image(&scene, &field, &camera, &options, &|_| {});
    let packed = PackedScene::new(&scene, &params, &camera, samples, shadows.as_ref()).unwrap();
    let gpu_way = reference::render_image(&packed, &PackedDecoder::new(&params));
    // Rays come from a matrix here and from a quaternion on the CPU: the last bits differ,
    // and a ray grazing an edge turns that into a visible, but small, change of its chord.
    let mut worst = [0.0f32; 3];
    for (i, c) in gpu_way.iter().enumerate() {
        for k in 0..3 {
            worst[0] = worst[0].max((c.rgb[k] - cpu.rgb[i][k]).abs());
        }
        worst[1] = worst[1].max((c.opacity - cpu.opacity[i]).abs());
        worst[2] = worst[2].max((c.depth - cpu.depth[i]).abs());
    }
    assert!(
        worst.iter().all(|&w| w < 1e-3),
        "largest differences (rgb, opacity, depth) {worst:?}"
    );
    // Not a trivial scene: objects cover part of the image, and overlap along some rays.
    let covered = cpu.opacity.iter().filter(|&&a| a > 0.5).count();
    assert!(covered > 40 && covered < 300, "{covered} covered pixels");
}

#[test]
fn the_shaders_algorithm_renders_what_the_cpu_renders() {
    assert_reference_matches_cpu(None);
}

#[test]
fn the_shaders_algorithm_casts_the_cpus_shadows() {
    assert_reference_matches_cpu(Some(shadows()));
    // And the shadows change the image.
    let params = decoder();
    let (scene, camera) = (three_objects(), camera(20));
    let d = PackedDecoder::new(&params);
    let plain = reference::render_image(
        &PackedScene::new(&scene, &params, &camera, 24, None).unwrap(),
        &d,
    );
    let s = shadows();
    let shaded = reference::render_image(
        &PackedScene::new(&scene, &params, &camera, 24, Some(&s)).unwrap(),
        &d,
    );
    let darker = plain
        .iter()
        .zip(&shaded)
        .filter(|(a, b)| a.opacity > 0.5 && b.rgb[0] < a.rgb[0] - 0.02)
        .count();
    assert!(darker > 0, "no object pixel is shadowed");
}

/// With occupancy grids and termination, the shader's algorithm leaves out what the CPU's
/// sparse render leaves out: the same image, and not the dense one.
#[test]
fn the_shaders_algorithm_skips_and_stops_where_the_cpu_does() {
    use crate::raytrace::PlacedVolume;
    use crate::render::{OccupancyConfig, OccupancyGrid, RayColor, render_rays_skipping};

    let (params, scene, camera, samples) = reference_case();
    let cpu_decoder = CpuDecoder::new(&params);
    let field = cpu_decoder.for_scene(&scene).unwrap();
    let volumes = PlacedVolume::of_scene(&scene);
    // For each object, a threshold that empties about half its box, so that skipping changes
    // the image (this decoder's density is near 12/m everywhere).
    let grids: Vec<OccupancyGrid> = volumes
        .iter()
        .enumerate()
        .map(|(v, placed)| {
            (0..400)
                .map(|i| {
                    let config = OccupancyConfig {
                        resolution: 8,
                        threshold: 10.0 + 0.01 * i as f32,
                    };
                    OccupancyGrid::build(&field, v as u32, &placed.volume, &config)
                })
                .min_by(|a, b| {
                    let off = |g: &OccupancyGrid| (g.occupied_fraction() - 0.5).abs();
                    off(a).total_cmp(&off(b))
                })
                .unwrap()
        })
        .collect();
    assert!(
        grids
            .iter()
            .all(|g| (0.2..0.8).contains(&g.occupied_fraction())),
        "{:?}",
        grids
            .iter()
            .map(|g| g.occupied_fraction())
            .collect::<Vec<_>>()
    );
    let packed_grids: Vec<PackedGrid> = grids.iter().map(PackedGrid::from).collect();
    let termination = 0.05;
    let options = RenderOptions {
        samples_per_ray: samples,
        termination,
        ..RenderOptions::default()
    };
    let cpu = render_rays_skipping(
        &volumes,
        &field,
        Some(&grids),
        &camera.rays(),
        scene.background,
        &options,
        &|_| {},
    );
    let packed = PackedScene::new(&scene, &params, &camera, samples, None).unwrap();
    let d = PackedDecoder::new(&params);
    let dense = reference::render_image(&packed, &d);
    let sparse = reference::render_image(
        &packed
            .clone()
            .with_skipping(Some(&packed_grids), termination)
            .unwrap(),
        &d,
    );
    let gap = |a: &[RayColor], b: &[RayColor]| {
        a.iter()
            .zip(b)
            .flat_map(|(a, b)| {
                (0..3)
                    .map(move |k| (a.rgb[k] - b.rgb[k]).abs())
                    .chain([(a.opacity - b.opacity).abs()])
            })
            .fold(0.0f32, f32::max)
    };
    assert!(gap(&sparse, &cpu) < 1e-3, "{}", gap(&sparse, &cpu));
    assert!(gap(&sparse, &dense) > 0.02, "{}", gap(&sparse, &dense));
    // Termination alone: within the threshold of the dense image where it applies.
    let stopped = reference::render_image(&packed.with_skipping(None, termination).unwrap(), &d);
    assert!(gap(&stopped, &dense) <= termination + 1e-4);
}

#[test]
fn skipping_needs_one_grid_per_object_and_a_transmittance() {
    let params = decoder();
    let packed = PackedScene::new(&three_objects(), &params, &camera(8), 16, None).unwrap();
    assert!(packed.clone().with_skipping(None, 1.0).is_err());
    assert!(packed.clone().with_skipping(None, f32::NAN).is_err());
    let volume = Volume::cuboid(Vec3::splat(0.1)).unwrap();
    let one = [PackedGrid::from(&crate::render::OccupancyGrid::full(
        &volume, 4,
    ))];
    let err = packed.with_skipping(Some(&one), 0.0).unwrap_err();
    assert!(err.to_string().contains("3 objects"), "{err}");
}

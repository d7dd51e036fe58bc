//! What users see reflects: neural objects', cameras' and messages' values written through
//! bevy_reflect's serde as RON and read back with the app's type registry are what they were.

use bevy::reflect::serde::{ReflectDeserializer, ReflectSerializer};
use serde::de::DeserializeSeed;

use super::*;

/// `value` to RON and back through the registry.
fn round_trip<T: Reflect + FromReflect>(value: &T, registry: &bevy::reflect::TypeRegistry) -> T {
    let text = ron::to_string(&ReflectSerializer::new(value, registry)).unwrap();
    let mut reader = ron::Deserializer::from_str(&text).unwrap();
    let back = ReflectDeserializer::new(registry)
        .deserialize(&mut reader)
        .unwrap();
    T::from_reflect(back.as_partial_reflect()).unwrap_or_else(|| panic!("{text}"))
}

#[test]
fn neural_objects_cameras_and_messages_reflect_and_round_trip_through_ron() {
    let app = app(model_dir("reflect"));
    let registry = app.world().resource::<AppTypeRegistry>().read();
    for name in ["NeuralObject", "ObjectVolume", "Latent", "NeuralCamera"] {
        let registration = registry
            .get_with_short_type_path(name)
            .unwrap_or_else(|| panic!("{name} is not registered"));
        assert!(
            registration.data::<ReflectComponent>().is_some(),
            "{name} reflects as a component"
        );
    }
    let object = NeuralObject {
        name: "left shoe".into(),
    };
    assert_eq!(round_trip(&object, &registry).name, object.name);
    for volume in [
        nerfgrasp::scene::Volume::Sphere { radius: 0.1 },
        nerfgrasp::scene::Volume::Cuboid {
            half_extents: Vec3::new(0.15, 0.06, 0.05),
        },
    ] {
        assert_eq!(round_trip(&ObjectVolume(volume), &registry).0, volume);
    }
    let latent = Latent(vec![0.5, -1.25, 3.0]);
    assert_eq!(round_trip(&latent, &registry), latent);
    let mut camera = NeuralCamera::square(32).unwrap();
    camera.intrinsics.cx = 14.0;
    camera.samples_per_ray = 48;
    camera.shadows = Some(CameraShadows::default());
    let back = round_trip(&camera, &registry);
    assert_eq!(back.intrinsics, camera.intrinsics);
    assert_eq!(back.samples_per_ray, 48);
    assert_eq!(back.shadows, camera.shadows);

    // Messages too: a request with a core grasp and a bin, an outcome with a trajectory.
    for name in [
        "FitLatents",
        "LatentsFitted",
        "ProposeGrasps",
        "GraspsProposed",
        "ExecuteGrasp",
        "GraspExecuted",
        "NerfgraspError",
    ] {
        assert!(
            registry.get_with_short_type_path(name).is_some(),
            "{name} is not registered"
        );
    }
    let request = ExecuteGrasp {
        object: Entity::from_raw_u32(7).unwrap(),
        grasp: top_down(Vec3::new(0.01, 0.02, 0.03)),
        trials: 20,
        place: Some(PlaceTarget {
            at: Vec3::new(0.2, 0.0, -0.1),
            bin: Some(BinWalls {
                inner_half: Vec2::splat(0.06),
                height: 0.05,
                thickness: 0.01,
            }),
        }),
    };
    let back = round_trip(&request, &registry);
    assert_eq!(
        (back.object, back.grasp, back.trials, back.place),
        (request.object, request.grasp, request.trials, request.place)
    );
    let outcome = GraspExecuted {
        object: request.object,
        held: true,
        score: Some(0.75),
        placed: Some(Placed {
            held: true,
            placed: false,
            distance: 0.04,
            // Not reflected: comes back as the default.
            diagnosis: Default::default(),
            trajectory: vec![TrajectorySample {
                time: 0.5,
                phase: nerfgrasp::grasp::pick_place::Phase::Carry,
                tcp: Transform::from_xyz(0.0, 0.2, 0.0),
                object: Transform::from_xyz(0.0, 0.1, 0.0),
            }],
        }),
    };
    assert_eq!(round_trip(&outcome, &registry), outcome);
    // A proposal request with the rehearsal's whole configuration, and a proposal with the
    // filter's verdict.
    let propose = ProposeGrasps {
        top_k: 3,
        ground: Some(0.0),
        approach: 0.08,
        method: nerfgrasp::grasp::planner::ProposalMethod::Rehearsed {
            candidates: 64,
            rehearsal: nerfgrasp::grasp::rehearsal::RehearsalConfig {
                trials: 9,
                ..default()
            },
        },
        objects: vec![request.object],
        ..default()
    };
    let back = round_trip(&propose, &registry);
    assert_eq!(format!("{back:?}"), format!("{propose:?}"));
    let proposal = ProposedGrasp {
        transform: Transform::from_xyz(0.0, 0.1, 0.0),
        score: 0.6,
        core: top_down(Vec3::ZERO),
        filter: Some(GraspVerdict {
            open_density: Some(0.25),
            closed_density: None,
            below_ground: false,
            approach_density: Some(0.5),
            keep: true,
        }),
    };
    let back = round_trip(&GraspProposals(vec![proposal]), &registry);
    assert_eq!(format!("{:?}", back.0), format!("{:?}", [proposal]));
}

/// Neural scenes hold no asset handles: a handle met while loading one is a bug.
struct NoAssets;

impl bevy::asset::LoadFromPath for NoAssets {
    fn load_from_path_erased(
        &mut self,
        _: std::any::TypeId,
        path: bevy::asset::AssetPath<'static>,
    ) -> bevy::asset::UntypedHandle {
        panic!("a neural scene asked for the asset {path}")
    }
}

/// A scene of neural objects and a camera saves as Bevy's own dynamic world (RON) and loads
/// into another app: names, poses, volumes, latents and the camera come back as they were.
#[test]
fn a_scene_of_neural_objects_saves_and_loads_through_bevys_dynamic_world() {
    use bevy::world_serialization::serde::WorldDeserializer;
    use bevy::world_serialization::{DynamicWorld, DynamicWorldBuilder};

    // Bevy registers its reflected types by itself only with its `reflect_auto_register`
    // feature, which this build leaves off: `Transform` is registered here, as a host would.
    let mut app = app(model_dir("scene-save"));
    app.register_type::<Transform>();
    let objects = [
        (
            "left",
            Transform::from_xyz(0.1, 0.06, 0.0).with_rotation(Quat::from_rotation_y(0.4)),
            nerfgrasp::scene::Volume::Cuboid {
                half_extents: Vec3::new(0.15, 0.06, 0.05),
            },
            vec![0.25, -0.5],
        ),
        (
            "right",
            Transform::from_xyz(-0.2, 0.05, 0.1),
            nerfgrasp::scene::Volume::Sphere { radius: 0.05 },
            vec![1.0, 2.0],
        ),
    ];
    let mut spawned: Vec<Entity> = objects
        .iter()
        .map(|(name, at, volume, latent)| {
            app.world_mut()
                .spawn((
                    NeuralObject {
                        name: (*name).into(),
                    },
                    *at,
                    ObjectVolume(*volume),
                    Latent(latent.clone()),
                ))
                .id()
        })
        .collect();
    let mut lens = NeuralCamera::square(24).unwrap();
    lens.intrinsics.cy = 11.0;
    let view = Transform::from_xyz(0.0, 0.3, 0.8).looking_at(Vec3::ZERO, Vec3::Y);
    spawned.push(app.world_mut().spawn((lens, view)).id());

    let text = {
        let registry = app.world().resource::<AppTypeRegistry>().read();
        DynamicWorldBuilder::from_world(app.world(), &registry)
            .deny_all()
            .allow_component::<NeuralObject>()
            .allow_component::<ObjectVolume>()
            .allow_component::<Latent>()
            .allow_component::<NeuralCamera>()
            .allow_component::<Transform>()
            .extract_entities(spawned.into_iter())
            .build()
            .serialize(&registry)
            .unwrap()
    };
    assert!(text.contains("left") && text.contains("Sphere"), "{text}");
    assert!(text.contains("Transform"), "{text}");

    let mut other = self::app(model_dir("scene-load"));
    other.register_type::<Transform>();
    let world: DynamicWorld = {
        let registry = other.world().resource::<AppTypeRegistry>().read();
        let mut reader = ron::Deserializer::from_str(&text).unwrap();
        WorldDeserializer {
            type_registry: &registry,
            load_from_path: &mut NoAssets,
        }
        .deserialize(&mut reader)
        .unwrap()
    };
    world
        .write_to_world(other.world_mut(), &mut Default::default())
        .unwrap();
    let w = other.world_mut();
    let mut loaded: Vec<(String, Transform, nerfgrasp::scene::Volume, Vec<f32>)> = w
        .query::<(&NeuralObject, &Transform, &ObjectVolume, &Latent)>()
        .iter(w)
        .map(|(o, t, v, l)| (o.name.clone(), *t, v.0, l.0.clone()))
        .collect();
    loaded.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(loaded.len(), 2);
    for ((name, at, volume, latent), back) in objects.iter().zip(&loaded) {
        assert_eq!(
            (*name, *at, *volume, latent),
            (back.0.as_str(), back.1, back.2, &back.3)
        );
    }
    let cameras: Vec<(NeuralCamera, Transform)> = w
        .query::<(&NeuralCamera, &Transform)>()
        .iter(w)
        .map(|(c, t)| (*c, *t))
        .collect();
    assert_eq!(cameras.len(), 1);
    assert_eq!(cameras[0].0.intrinsics, lens.intrinsics);
    assert_eq!(cameras[0].1, view);
}

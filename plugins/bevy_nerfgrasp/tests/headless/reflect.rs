//! What users see reflects: neural objects' and cameras' components written through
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
fn neural_objects_and_cameras_reflect_and_round_trip_through_ron() {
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
}

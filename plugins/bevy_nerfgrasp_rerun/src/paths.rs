//! Entity paths of the recording. Names become path parts with anything but letters, digits,
//! `_` and `-` replaced, so a user's object name can never split or escape its path.

use bevy::prelude::Entity;

/// A name as one path part (the same rule as file names, [`nerfgrasp::io::safe_file_stem`]).
pub fn part(name: &str) -> String {
    nerfgrasp::io::safe_file_stem(name)
}

/// `world/objects/<name>`; an unnamed object goes by its entity.
pub fn object_path(name: &str, entity: Entity) -> String {
    if name.is_empty() {
        format!("world/objects/{}", part(&entity.to_string()))
    } else {
        format!("world/objects/{}", part(name))
    }
}

/// `world/cameras/<name>` for a camera with a `Name`, else by its entity.
pub fn camera_path(name: Option<&str>, entity: Entity) -> String {
    match name {
        Some(n) if !n.is_empty() => format!("world/cameras/{}", part(n)),
        _ => format!("world/cameras/{}", part(&entity.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_cannot_escape_their_path() {
        let e = Entity::from_raw_u32(7).unwrap();
        assert_eq!(
            object_path("left shoe/../x", e),
            "world/objects/left_shoe____x"
        );
        assert_eq!(camera_path(Some("input"), e), "world/cameras/input");
        assert!(camera_path(None, e).starts_with("world/cameras/"));
    }
}

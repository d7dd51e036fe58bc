//! Proposals on the fitted surface: antipodal candidates drawn on the marching-cubes mesh of
//! an object's fitted density, exactly as the labels are drawn on the true mesh
//! ([`super::candidates`]), each ranked by Φ's score at its position.
//!
//! Why: Φ is trained only at labelled candidates, tool centres between two surfaces with an
//! approach the open gripper clears. A grid asks it about every point of the volume, most of
//! them unlike anything it was trained on; candidates on the fitted surface are the positions
//! it knows, and each comes with a rotation that squares the fingers to the fitted surface
//! and clears it.

use glam::Vec3;
use rapier3d::prelude::{SharedShape, TriMeshFlags};

use super::Grasp;
use super::candidates::{CandidateConfig, sample_candidates_above};
use super::gripper::Gripper;
use super::propose::{Proposal, ProposalObject};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::mesh::TriMesh;
use crate::mesh::bvh::Bvh;
use crate::pose::Pose;
use crate::rng::Rng;

/// Candidates drawn on the fitted surface of one object (`mesh`, object frame), ranked by Φ's
/// score, best first, in the world frame. The rotation is the candidate's own (fingers normal
/// to the fitted surface, approach clear of it, and of the ground plane `z = ground` (world)
/// when there is one). An empty mesh gives no proposals.
pub fn surface_proposals(
    decoder: &CpuDecoder,
    object: &ProposalObject,
    mesh: &TriMesh,
    gripper: &Gripper,
    config: &CandidateConfig,
    ground: Option<f32>,
    seed: u64,
) -> Result<Vec<Proposal>> {
    if mesh.triangles.is_empty() {
        return Ok(Vec::new());
    }
    let shape = SharedShape::trimesh_with_flags(
        mesh.positions.clone(),
        mesh.triangles.clone(),
        TriMeshFlags::MERGE_DUPLICATE_VERTICES,
    )
    .map_err(|e| Error::invalid("fitted surface", format!("not a usable mesh: {e}")))?;
    let bvh = Bvh::new(mesh);
    let mut rng = Rng::new(seed ^ 0x5F2A);
    let ground = ground
        .map(|z| Pose::from_translation(Vec3::Z * z).map(|g| object.pose.inverse().compose(&g)))
        .transpose()?;
    let candidates = sample_candidates_above(
        gripper,
        mesh,
        &bvh,
        shape.as_ref(),
        ground.as_ref(),
        config,
        &mut rng,
    );
    let positions: Vec<_> = candidates.iter().map(|g| g.position).collect();
    let predicted = decoder.grasp_predict(&vec![0; positions.len()], &positions, object.latent);
    let width = gripper.max_opening();
    let mut out: Vec<Proposal> = candidates
        .iter()
        .zip(predicted)
        .map(|(c, (score, _))| Proposal {
            object: 0,
            grasp: Grasp {
                position: c.position,
                rotation: c.rotation,
                width,
                score,
            }
            .transformed(&object.pose),
            filter: None,
            rehearsal: None,
            clutter: None,
        })
        .collect();
    out.sort_by(|a, b| b.grasp.score.total_cmp(&a.grasp.score));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::field::{DecoderParams, FieldConfig};
    use crate::grasp::gripper::project_gripper_path;
    use crate::pose::Pose;
    use crate::scene::Volume;

    #[test]
    fn candidates_on_a_box_surface_come_ranked_by_the_head_and_clear() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        let params = DecoderParams::init(FieldConfig::default(), 3).unwrap();
        let decoder = CpuDecoder::new(&params);
        let latent = vec![0.1; params.config.latent_dim];
        let half = Vec3::new(0.02, 0.03, 0.06);
        let pose = Pose::from_translation(Vec3::new(0.3, 0.0, 0.1)).unwrap();
        let object = ProposalObject {
            pose,
            volume: Volume::cuboid(half * 1.5).unwrap(),
            latent: &latent,
        };
        let mesh = crate::mesh::cuboid(half);
        let config = CandidateConfig {
            count: 30,
            ..CandidateConfig::default()
        };
        let ranked =
            surface_proposals(&decoder, &object, &mesh, &gripper, &config, None, 0).unwrap();
        assert_eq!(ranked.len(), 30);
        assert!(
            ranked
                .windows(2)
                .all(|w| w[0].grasp.score >= w[1].grasp.score)
        );
        let box_shape = SharedShape::cuboid(half.x, half.y, half.z);
        for p in &ranked {
            // Back in the object frame: between two faces, and the open gripper clear.
            let local = p.grasp.transformed(&pose.inverse());
            assert!(local.position.abs().cmple(half + 1e-4).all());
            assert!(super::super::candidates::open_gripper_clear(
                &gripper,
                box_shape.as_ref(),
                &local.pose().unwrap()
            ));
            let want = decoder.grasp_predict(&[0], &[local.position], &latent)[0].0;
            assert!((p.grasp.score - want).abs() < 1e-6);
        }
        assert!(
            surface_proposals(
                &decoder,
                &object,
                &TriMesh::default(),
                &gripper,
                &config,
                None,
                0
            )
            .unwrap()
            .is_empty()
        );
    }
}

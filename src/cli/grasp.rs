//! `nerfgrasp grasp`: grasp proposals for every object of a scene, through their latents,
//! passed through the collision filter.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::Args;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::grasp::filter::{FilterConfig, FilterVerdict, GripperClouds};
use nerfgrasp::grasp::gripper::Gripper;
use nerfgrasp::grasp::picture::{grasp_camera, open_at, render_state, strip};
use nerfgrasp::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES, propose_in_scene};
use nerfgrasp::grasp::propose::ProposalConfig;
use nerfgrasp::grasp::rehearsal::{MAX_REHEARSAL, RehearsalConfig};
use nerfgrasp::io::OutputSet;
use nerfgrasp::mesh::TriMesh;
use nerfgrasp::occupancy::{DensityGrid, SURFACE_DENSITY};
use nerfgrasp::pose::Pose;
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::scene::Scene;
use nerfgrasp::train::model::Model;
use nerfgrasp::{Error, Result};
use serde::Serialize;

use super::bounds;
use super::grasps::GripperArgs;

#[derive(Args, Debug)]
pub struct GraspArgs {
    /// Model folder (decoders; its `filter.json` gives the filter's thresholds).
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// Scene JSON whose objects carry fitted latents (what `nerfgrasp fit` writes).
    #[arg(long)]
    scene: PathBuf,
    /// Grasps to propose.
    #[arg(long, default_value_t = ProposalConfig::default().top_k)]
    top_k: usize,
    /// Where proposals come from: Φ on a grid (the paper), candidates on each fitted surface
    /// ranked by Φ, or those rehearsed in the grasp trial on the fitted shape.
    #[arg(long, value_enum, default_value_t = MethodArg::Rehearsed)]
    method: MethodArg,
    /// Candidates drawn on each fitted surface (`surface`, `rehearsed`).
    #[arg(long, default_value_t = SURFACE_CANDIDATES, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_CANDIDATES))]
    candidates: usize,
    #[command(flatten)]
    rehearsal: RehearsalArgs,
    /// Grid points per axis over each object's volume.
    #[arg(
        long,
        default_value_t = ProposalConfig::default().resolution,
        value_parser = bounds::count(1, nerfgrasp::grasp::MAX_PROPOSAL_GRID)
    )]
    resolution: usize,
    /// Skip grasps closer than this (metres) to a better one on the same object.
    #[arg(long, default_value_t = ProposalConfig::default().min_separation)]
    min_separation: f32,
    #[command(flatten)]
    filter: FilterArgs,
    #[command(flatten)]
    gripper: GripperArgs,
    /// Proposals JSON to write (world-frame grasps, best first).
    #[arg(long)]
    out: PathBuf,
    /// Also draw each proposal: the open gripper at the grasp on the object's reconstructed
    /// mesh (marching cubes of the fitted field), side by side in one PNG.
    #[arg(long)]
    picture: Option<PathBuf>,
}

/// `--method`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum MethodArg {
    Grid,
    Surface,
    Rehearsed,
}

impl GraspArgs {
    fn method(&self) -> ProposalMethod {
        match self.method {
            MethodArg::Grid => ProposalMethod::Grid,
            MethodArg::Surface => ProposalMethod::Surface {
                candidates: self.candidates,
            },
            MethodArg::Rehearsed => ProposalMethod::Rehearsed {
                candidates: self.candidates,
                rehearsal: self.rehearsal.config(),
            },
        }
    }
}

/// The rehearsal's settings on the command line (`--method rehearsed`, and `eval grasps`'
/// rehearsed rows); the range of each is checked as it is parsed, `RehearsalConfig::validate`
/// checks the whole.
#[derive(Args, Debug)]
pub struct RehearsalArgs {
    /// Best candidates rehearsed per object on the fitted shape.
    #[arg(long, default_value_t = RehearsalConfig::default().proposals, value_parser = bounds::count(1, MAX_REHEARSAL))]
    rehearse_proposals: usize,
    /// Perturbed trials of each rehearsal.
    #[arg(long, default_value_t = RehearsalConfig::default().trials, value_parser = bounds::count(1, MAX_REHEARSAL))]
    rehearse_trials: usize,
    /// Candidates rehearsed in a second round on an object left with fewer good places than
    /// the top K (0: no second round).
    #[arg(long, default_value_t = RehearsalConfig::default().extra, value_parser = bounds::count(0, MAX_REHEARSAL))]
    rehearse_extra: usize,
    /// Refuse a grasp that held in fewer than this fraction of its rehearsal trials (0 to 1).
    #[arg(long, default_value_t = RehearsalConfig::default().min_score, value_parser = bounds::fraction)]
    rehearse_min_score: f32,
    /// Best places over all objects rehearsed again among the fitted neighbours on the table,
    /// in a scene of several objects (0: none).
    #[arg(long, default_value_t = RehearsalConfig::default().clutter, value_parser = bounds::count(0, MAX_REHEARSAL))]
    rehearse_clutter: usize,
    /// Perturbed clutter trials of each place rehearsed among the neighbours.
    #[arg(long, default_value_t = RehearsalConfig::default().clutter_trials, value_parser = bounds::count(1, MAX_REHEARSAL))]
    rehearse_clutter_trials: usize,
}

impl RehearsalArgs {
    pub fn config(&self) -> RehearsalConfig {
        RehearsalConfig {
            proposals: self.rehearse_proposals,
            trials: self.rehearse_trials,
            extra: self.rehearse_extra,
            min_score: self.rehearse_min_score,
            clutter: self.rehearse_clutter,
            clutter_trials: self.rehearse_clutter_trials,
            ..RehearsalConfig::default()
        }
    }
}

/// The collision filter's settings on the command line.
#[derive(Args, Debug)]
pub struct FilterArgs {
    /// Skip the collision filter (the raw top-K of the grasp decoder).
    #[arg(long)]
    no_filter: bool,
    /// Height (world z) of a ground plane the gripper may not go below.
    #[arg(long)]
    ground: Option<f32>,
    /// Override the model's open-gripper density threshold.
    #[arg(long)]
    t_open: Option<f32>,
    /// Override the model's closed-gripper density threshold.
    #[arg(long)]
    t_closed: Option<f32>,
}

impl FilterArgs {
    /// The filter to use with the model in `model_dir`, or none with `--no-filter`.
    pub fn config(&self, model_dir: &Path) -> Result<Option<FilterConfig>> {
        if self.no_filter {
            return Ok(None);
        }
        let base = FilterConfig::for_model(model_dir)?;
        let config = FilterConfig {
            ground: self.ground.or(base.ground),
            t_open: self.t_open.unwrap_or(base.t_open),
            t_closed: self.t_closed.unwrap_or(base.t_closed),
            ..base
        };
        config.validate()?;
        Ok(Some(config))
    }
}

/// What `nerfgrasp grasp` writes. `grasps`, `objects` and `filter_verdicts` run in parallel.
#[derive(Serialize)]
struct GraspOutput {
    model: PathBuf,
    scene: PathBuf,
    proposal: ProposalConfig,
    method: ProposalMethod,
    filter: Option<FilterConfig>,
    /// World frame, best first; `score` is the grasp decoder's predicted success.
    grasps: Vec<Grasp>,
    /// Index of the scene object each grasp is on.
    objects: Vec<usize>,
    filter_verdicts: Vec<Option<FilterVerdict>>,
    /// With `--method rehearsed`: the fraction of trials each grasp held on the fitted shape.
    rehearsals: Vec<Option<f32>>,
}

pub fn run(args: GraspArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let scene = Scene::load(&args.scene)?;
    let gripper = args.gripper.load()?;
    let proposal = ProposalConfig {
        resolution: args.resolution,
        top_k: args.top_k,
        min_separation: args.min_separation,
    };
    let method = args.method();
    let filter = args.filter.config(&args.model)?;
    let start = Instant::now();
    let decoder = CpuDecoder::new(&model.params);
    let clouds = match &filter {
        Some(f) => Some(GripperClouds::sample(&gripper, f)?),
        None => None,
    };
    let proposals = propose_in_scene(
        &decoder,
        &scene,
        &gripper,
        &proposal,
        &method,
        clouds.as_ref().zip(filter.as_ref()),
    )
    .map_err(|e| e.in_file(&args.scene))?;
    let seconds = start.elapsed().as_secs_f64();
    let output = GraspOutput {
        model: args.model,
        scene: args.scene,
        proposal,
        method,
        filter,
        grasps: proposals.iter().map(|p| p.grasp).collect(),
        objects: proposals.iter().map(|p| p.object).collect(),
        filter_verdicts: proposals.iter().map(|p| p.filter).collect(),
        rehearsals: proposals.iter().map(|p| p.rehearsal).collect(),
    };
    // The proposals and their picture, or neither (a picture with nothing to draw, say).
    let mut outputs = OutputSet::new();
    outputs.write_json(&args.out, &output)?;
    if let Some(path) = &args.picture {
        outputs.write_bytes(path, &draw(&decoder, &scene, &gripper, &output, path)?)?;
    }
    outputs.commit()?;
    println!(
        "wrote {} ({} grasps on {} objects{}, {seconds:.2} s)",
        args.out.display(),
        output.grasps.len(),
        scene.objects.len(),
        if output.filter.is_some() {
            ", collision-filtered"
        } else {
            ", unfiltered"
        },
    );
    let asked = output.proposal.top_k;
    if output.grasps.len() < asked && matches!(output.method, ProposalMethod::Rehearsed { .. }) {
        println!(
            "  only {} of the {asked} asked for held in their rehearsal on the fitted shape (--rehearse-min-score)",
            output.grasps.len(),
        );
    }
    if let Some(path) = &args.picture {
        println!("wrote {}", path.display());
    }
    for (g, o) in output.grasps.iter().zip(&output.objects) {
        println!(
            "  object {o} ({}): score {:.2} at {:.3?}",
            scene.objects[*o].name,
            g.score,
            g.position.to_array()
        );
    }
    Ok(())
}

/// One tile per proposal: its object's reconstructed mesh and the open gripper at the grasp;
/// the bytes of the PNG for `path`.
fn draw(
    decoder: &CpuDecoder,
    scene: &Scene,
    gripper: &Gripper,
    output: &GraspOutput,
    path: &Path,
) -> Result<Vec<u8>> {
    const SIZE: u32 = 256;
    let mut meshes: Vec<Option<Arc<TriMesh>>> = vec![None; scene.objects.len()];
    let mut tiles = Vec::new();
    for (grasp, &o) in output.grasps.iter().zip(&output.objects) {
        let object = &scene.objects[o];
        let mesh = match &meshes[o] {
            Some(mesh) => mesh.clone(),
            None => {
                let field = decoder.bind(&[object.latent.as_slice()]);
                let volume = [PlacedVolume::new(Pose::IDENTITY, object.volume)];
                let grid = DensityGrid::sample(&volume, &field, 64)?;
                let mesh = Arc::new(grid.mesh(SURFACE_DENSITY));
                meshes[o] = Some(mesh.clone());
                mesh
            }
        };
        let state = open_at(gripper, &grasp.pose()?, object.pose);
        let camera = grasp_camera(gripper, &state, SIZE, 0.45)?;
        tiles.push(render_state(gripper, mesh, &state, &camera, 4)?);
    }
    if tiles.is_empty() {
        return Err(Error::invalid(
            "--picture",
            "there are no proposals to draw",
        ));
    }
    let (width, height, pixels) = strip(&tiles);
    nerfgrasp::render::image::encode_rgb8(path, width, height, pixels)
}

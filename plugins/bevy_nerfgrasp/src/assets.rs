//! The model and the gripper as Bevy assets, each with its `AssetLoader`. By default the
//! plugin loads the shipped shoe model and the project's 8 cm gripper, which it embeds
//! (`embedded://bevy_nerfgrasp/...`): nothing is read from the source tree, so the defaults
//! work from crates.io. Any path the app's asset sources serve works as well (its `assets/`
//! folder), and folders on disk through [`NerfgraspAssets::from_files`].
//!
//! Loaders read through the asset source, every file bounded before it is held, and every way
//! a file can be wrong is the core's typed error naming it.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use bevy::asset::io::{AssetReaderError, AssetSourceBuilder, Reader, file::FileAssetReader};
use bevy::asset::{AssetLoader, AssetPath, LoadContext};
use bevy::prelude::*;
use bevy::tasks::futures_lite::AsyncReadExt;
use nerfgrasp::Error;
use nerfgrasp::grasp::filter::FilterConfig;
use nerfgrasp::grasp::gripper::{Gripper, GripperSpec, SHIPPED_GRIPPERS};
use nerfgrasp::io::MAX_FILE_BYTES;
use nerfgrasp::mesh::TriMesh;
use nerfgrasp::mesh::obj::MAX_MESH_FILE_BYTES;
use nerfgrasp::train::model::{
    DECODERS_FILE, FILTER_FILE, LATENTS_FILE, Model, ModelRecord, RECORD_FILE, shipped,
};
use nerfgrasp::urdf::MAX_URDF_BYTES;

/// The shipped shoe model, embedded in the plugin: its `model.json`.
pub const EMBEDDED_MODEL: &str = "embedded://bevy_nerfgrasp/models/shoes/model.json";

/// The project's 8 cm parallel-jaw gripper, embedded in the plugin (the 6 and 14 cm ones
/// beside it, [`NerfgraspAssets::with_shipped_gripper`]).
pub const EMBEDDED_GRIPPER: &str = "embedded://bevy_nerfgrasp/grippers/parallel_jaw_8cm.urdf";

/// Where the plugin's embedded source keeps the project's grippers.
const EMBEDDED_GRIPPER_DIR: &str = "bevy_nerfgrasp/grippers";

/// The asset source that serves the file system from its root, for model folders and grippers
/// outside the app's `assets/` folder ([`register_file_source`]).
pub const FILE_SOURCE: &str = "nerfgrasp-file";

/// Largest `model.json` read: a record of a few hundred bytes.
const MAX_RECORD_BYTES: u64 = 1 << 20;

/// A model folder: its decoders and latent table, and the grasp filter's thresholds
/// (`filter.json`, or the defaults where the folder has none). Loaded from its `model.json`.
#[derive(Asset, TypePath, Clone)]
pub struct ModelAsset {
    /// The decoders and latent table.
    pub model: Arc<Model>,
    /// The grasp filter's settings.
    pub filter: FilterConfig,
}

/// A parallel-jaw gripper from a URDF, its mesh files read beside it.
#[derive(Asset, TypePath, Clone)]
pub struct GripperAsset(pub Arc<Gripper>);

/// Which model and gripper the plugin loads, as asset paths.
#[derive(Clone, Debug)]
pub struct NerfgraspAssets {
    /// A model folder's `model.json`; its other files are read beside it.
    pub model: AssetPath<'static>,
    /// Any parallel-jaw URDF: primitives or meshes (`package://`, `file://` or relative paths).
    pub gripper: AssetPath<'static>,
    /// Its palm link, finger joints and tool-centre link, by name (the gripper loader's
    /// settings).
    pub gripper_spec: GripperSpec,
}

impl Default for NerfgraspAssets {
    /// The shipped shoe model and the project's 8 cm gripper, both embedded.
    fn default() -> Self {
        NerfgraspAssets {
            model: AssetPath::from(EMBEDDED_MODEL),
            gripper: AssetPath::from(EMBEDDED_GRIPPER),
            gripper_spec: GripperSpec::default(),
        }
    }
}

impl NerfgraspAssets {
    /// A model folder and a gripper URDF on disk, read through [`FILE_SOURCE`]. The app must
    /// have that source: `NerfgraspPlugin` registers it when it adds the `AssetPlugin` itself;
    /// an app that adds `AssetPlugin` (or `DefaultPlugins`) calls [`register_file_source`]
    /// before it.
    pub fn from_files(model_folder: &Path, gripper: &Path, gripper_spec: GripperSpec) -> Self {
        NerfgraspAssets::default()
            .with_model_folder(model_folder)
            .with_gripper_file(gripper, gripper_spec)
    }

    /// These assets with the model folder on disk instead. The shipped model's relative path
    /// (`assets/models/shoes`) where no such folder is names the embedded copy, as in the core.
    pub fn with_model_folder(self, folder: &Path) -> Self {
        let model = if nerfgrasp::train::model::is_embedded(folder) {
            AssetPath::from(EMBEDDED_MODEL)
        } else {
            file_asset(&folder.join(RECORD_FILE))
        };
        NerfgraspAssets { model, ..self }
    }

    /// These assets with a gripper URDF on disk instead. One of the project's grippers by its
    /// checkout-relative path (`assets/grippers/…`) where no such file is names the embedded
    /// copy, as in the core ([`Gripper::load`]).
    pub fn with_gripper_file(self, urdf: &Path, gripper_spec: GripperSpec) -> Self {
        let gripper = match nerfgrasp::grasp::gripper::compiled_in_name(urdf) {
            Some(name) => embedded_gripper(name),
            None => file_asset(urdf),
        };
        NerfgraspAssets {
            gripper,
            gripper_spec,
            ..self
        }
    }

    /// These assets with one of the project's grippers by its opening (8, 6 or 14 cm), from the
    /// embedded source; another opening is refused.
    pub fn with_shipped_gripper(self, opening_cm: u32) -> nerfgrasp::Result<Self> {
        let (name, _) = nerfgrasp::grasp::gripper::shipped_gripper(opening_cm)?;
        Ok(NerfgraspAssets {
            gripper: embedded_gripper(name),
            gripper_spec: GripperSpec::default(),
            ..self
        })
    }
}

/// A gripper of [`SHIPPED_GRIPPERS`] in the embedded source.
fn embedded_gripper(file_name: &str) -> AssetPath<'static> {
    AssetPath::from(format!("embedded://{EMBEDDED_GRIPPER_DIR}/{file_name}"))
}

/// A path on disk as an asset path of [`FILE_SOURCE`]: made absolute against the working
/// directory and its `.` and `..` resolved, as the asset server refuses paths that climb.
pub fn file_asset(path: &Path) -> AssetPath<'static> {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    AssetPath::from_path_buf(normalised(&absolute)).with_source(FILE_SOURCE)
}

/// Register [`FILE_SOURCE`], the file system from its root. Must come before `AssetPlugin`.
pub fn register_file_source(app: &mut App) {
    app.register_asset_source(
        FILE_SOURCE,
        AssetSourceBuilder::new(|| Box::new(FileAssetReader::new("/"))),
    );
}

/// The shipped model's files and the project's grippers, in the app's embedded source.
pub(crate) fn embed_shipped(app: &mut App) {
    let registry = app
        .world_mut()
        .resource_mut::<bevy::asset::io::embedded::EmbeddedAssetRegistry>();
    let model = Path::new("bevy_nerfgrasp/models/shoes");
    for (name, bytes) in shipped::FILES {
        let path = model.join(name);
        registry.insert_asset(path.clone(), &path, bytes);
    }
    for (name, bytes) in SHIPPED_GRIPPERS {
        let path = Path::new(EMBEDDED_GRIPPER_DIR).join(name);
        registry.insert_asset(path.clone(), &path, bytes);
    }
}

/// How an asset path reads in an error.
fn label(path: &AssetPath<'_>) -> PathBuf {
    PathBuf::from(path.to_string())
}

/// All of `reader`, refused past `limit` bytes without holding more than one byte over.
async fn read_bounded(
    reader: &mut dyn Reader,
    path: &AssetPath<'_>,
    limit: u64,
) -> Result<Vec<u8>, Error> {
    let mut bytes = Vec::new();
    reader
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .await
        .map_err(|e| Error::io(label(path), e))?;
    if bytes.len() as u64 > limit {
        return Err(
            Error::invalid("", format!("more than {limit} bytes, refused")).in_file(label(path)),
        );
    }
    Ok(bytes)
}

/// Another file of the same asset source, bounded; `None` where there is no such file.
async fn read_beside(
    server: &AssetServer,
    path: &AssetPath<'_>,
    limit: u64,
) -> Result<Option<Vec<u8>>, Error> {
    let source = server
        .get_source(path.source())
        .map_err(|e| Error::invalid("", e.to_string()).in_file(label(path)))?;
    let mut reader = match source.reader().read(path.path()).await {
        Ok(reader) => reader,
        Err(AssetReaderError::NotFound(_)) => return Ok(None),
        Err(AssetReaderError::Io(source)) => {
            return Err(Error::Io {
                path: label(path),
                source,
            });
        }
        Err(other) => return Err(Error::invalid("", other.to_string()).in_file(label(path))),
    };
    read_bounded(&mut *reader, path, limit).await.map(Some)
}

/// A file of the same source as `base`, at `relative` to its folder.
fn sibling(base: &AssetPath<'_>, relative: &Path) -> AssetPath<'static> {
    let folder = base.path().parent().unwrap_or(Path::new(""));
    AssetPath::from_path_buf(normalised(&folder.join(relative)))
        .with_source(base.source().clone_owned())
}

/// `.` and `..` resolved lexically, for paths inside an asset source.
fn normalised(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::ParentDir => {
                out.pop();
            }
            Component::Normal(part) => out.push(part),
            _ => {}
        }
    }
    out
}

/// Loads a model folder from its `model.json` (by type: a folder has no extension of its own).
#[derive(TypePath)]
pub struct ModelLoader {
    server: AssetServer,
}

impl FromWorld for ModelLoader {
    fn from_world(world: &mut World) -> Self {
        ModelLoader {
            server: world.resource::<AssetServer>().clone(),
        }
    }
}

impl AssetLoader for ModelLoader {
    type Asset = ModelAsset;
    type Settings = ();
    type Error = Error;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<ModelAsset, Error> {
        let path = load_context.path().clone();
        let record = read_bounded(reader, &path, MAX_RECORD_BYTES).await?;
        let text = String::from_utf8_lossy(&record);
        nerfgrasp::io::parse_json::<ModelRecord>(label(&path), &text)?;
        let mut files = HashMap::new();
        for name in [DECODERS_FILE, LATENTS_FILE, FILTER_FILE] {
            let file = sibling(&path, Path::new(name));
            if let Some(bytes) = read_beside(&self.server, &file, MAX_FILE_BYTES).await? {
                files.insert(name, (label(&file), bytes));
            } else if name != FILTER_FILE {
                let missing =
                    std::io::Error::new(std::io::ErrorKind::NotFound, "not in the model folder");
                return Err(Error::io(label(&file), missing));
            }
        }
        let part = |name| {
            let (path, bytes) = &files[name];
            (path.as_path(), bytes.as_slice())
        };
        let model = Model::from_bytes(part(DECODERS_FILE), part(LATENTS_FILE), None)?;
        let filter = match files.get(FILTER_FILE) {
            Some((path, bytes)) => FilterConfig::from_calibration(path, bytes)?,
            None => FilterConfig::default(),
        };
        Ok(ModelAsset {
            model: Arc::new(model),
            filter,
        })
    }
}

/// Loads a parallel-jaw gripper URDF and the mesh files it names (`package://` and relative
/// paths within its asset source, `file://` from disk); its settings name the gripper's parts.
#[derive(TypePath)]
pub struct GripperLoader {
    server: AssetServer,
}

impl FromWorld for GripperLoader {
    fn from_world(world: &mut World) -> Self {
        GripperLoader {
            server: world.resource::<AssetServer>().clone(),
        }
    }
}

impl GripperLoader {
    /// The mesh `filename` names: the first of the core's candidate places that exists.
    async fn mesh(&self, urdf: &AssetPath<'_>, filename: &str) -> Result<Option<TriMesh>, Error> {
        if let Some(file) = filename.strip_prefix("file://") {
            return nerfgrasp::mesh::load_file(Path::new(file)).map(Some);
        }
        for candidate in nerfgrasp::urdf::mesh_candidates(urdf.path(), filename) {
            let path = AssetPath::from_path_buf(normalised(&candidate))
                .with_source(urdf.source().clone_owned());
            if let Some(bytes) = read_beside(&self.server, &path, MAX_MESH_FILE_BYTES).await? {
                return nerfgrasp::mesh::parse_file(&label(&path), &bytes).map(Some);
            }
        }
        Ok(None)
    }
}

impl AssetLoader for GripperLoader {
    type Asset = GripperAsset;
    type Settings = GripperSpec;
    type Error = Error;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        spec: &GripperSpec,
        load_context: &mut LoadContext<'_>,
    ) -> Result<GripperAsset, Error> {
        let path = load_context.path().clone();
        let urdf = read_bounded(reader, &path, MAX_URDF_BYTES).await?;
        let robot = nerfgrasp::urdf::parse(&label(&path), &urdf)?;
        let mut meshes = HashMap::new();
        for filename in nerfgrasp::urdf::mesh_filenames(&robot) {
            if let Some(mesh) = self.mesh(&path, &filename).await? {
                meshes.insert(filename, Arc::new(mesh));
            }
        }
        let gripper = Gripper::from_robot(&label(&path), robot, spec.clone(), &meshes)
            .map_err(|e| e.in_file(label(&path)))?;
        Ok(GripperAsset(Arc::new(gripper)))
    }

    fn extensions(&self) -> &[&str] {
        &["urdf"]
    }
}

//! Flags shared by several subcommands, as `#[command(flatten)]` groups: the profile, the
//! models of the learned routers, JSON output, and the checks of an image output's name and of
//! a list of electrodes.

use super::CmdError;
use crate::chip::Coord;
use crate::experiment::ModelPaths;
use crate::files::Output;
use crate::profile::{Profile, ProfileError};
use crate::route::{ModelFamily, RouterKind};
use clap::Args;
use std::path::{Path, PathBuf};

/// `--profile`.
#[derive(Debug, Clone, Default, Args)]
pub struct ProfileArg {
    /// Chip profile (default: the embedded sim-10x10).
    #[arg(long)]
    pub profile: Option<PathBuf>,
}

impl ProfileArg {
    /// `--profile` as an input file (none for the embedded default), for the output checks.
    pub fn inputs(&self) -> Vec<(&'static str, &Path)> {
        self.profile.iter().map(|p| ("--profile", p.as_path())).collect()
    }

    /// The profile named, or the embedded default.
    pub fn load(&self) -> Result<Profile, ProfileError> {
        Profile::load_or_default(self.profile.as_deref())
    }
}

/// `--model` and `--health-model`.
#[derive(Debug, Clone, Default, Args)]
pub struct ModelArgs {
    /// ONNX policy for rl, rl-raw and rl-online (default: the smallest fitting models/rl-NxN.onnx;
    /// rl-online also needs the checkpoint beside it).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// ONNX policy for rl-health and rl-twin (default: models/rl-health-NxN.onnx; rl-twin also
    /// needs the checkpoint beside it).
    #[arg(long)]
    pub health_model: Option<PathBuf>,
    /// Team manifest for marl (default: every models/marl-NxN-K.json of the smallest fitting
    /// size; the team with room for the droplets routed at once acts).
    #[arg(long)]
    pub team_model: Option<PathBuf>,
}

impl ModelArgs {
    /// The model files named, as inputs for the output checks.
    pub fn inputs(&self) -> Vec<(&'static str, &Path)> {
        let named = [
            ("--model", &self.model),
            ("--health-model", &self.health_model),
            ("--team-model", &self.team_model),
        ];
        named
            .into_iter()
            .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
            .collect()
    }

    /// The model files named, for an experiment.
    pub fn paths(&self) -> ModelPaths {
        ModelPaths {
            rl: self.model.clone(),
            rl_health: self.health_model.clone(),
            marl: self.team_model.clone(),
        }
    }

    /// The model given for `family`, if any.
    pub fn for_family(&self, family: ModelFamily) -> Option<&Path> {
        match family {
            ModelFamily::Rl => self.model.as_deref(),
            ModelFamily::RlHealth => self.health_model.as_deref(),
            ModelFamily::Marl => self.team_model.as_deref(),
        }
    }

    /// The model given for `kind`'s family, if any.
    pub fn for_router(&self, kind: RouterKind) -> Option<&Path> {
        kind.model_family().and_then(|f| self.for_family(f))
    }

    /// An error when a model flag is given that none of `routers` uses (it would be ignored).
    pub fn check_used_by(&self, routers: &[RouterKind]) -> Result<(), CmdError> {
        for family in [ModelFamily::Rl, ModelFamily::RlHealth, ModelFamily::Marl] {
            let used = routers.iter().any(|r| r.model_family() == Some(family));
            if self.for_family(family).is_some() && !used {
                let names: Vec<&str> = routers.iter().map(|r| r.name()).collect();
                return Err(CmdError::UnusedFlag {
                    flag: family.flag(),
                    routers: names.join(","),
                });
            }
        }
        for warning in self.warnings()? {
            eprintln!("warning: {warning}");
        }
        Ok(())
    }

    /// What the models named should be said of when loaded (a policy that cannot choose a
    /// move); a model of the wrong family for its flag is refused.
    pub fn warnings(&self) -> Result<Vec<String>, CmdError> {
        let mut out = Vec::new();
        for family in [ModelFamily::Rl, ModelFamily::RlHealth] {
            if let Some(path) = self.for_family(family) {
                out.extend(crate::route::model_warnings(path, family)?);
            }
        }
        Ok(out)
    }
}

/// `--json`.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct JsonArg {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Pretty JSON of `v`.
pub fn to_json<T: serde::Serialize>(v: &T) -> Result<String, CmdError> {
    Ok(serde_json::to_string_pretty(v)?)
}

/// Checks, before any work is done, that an image output flag names a format this build writes:
/// PNG, or JPEG for `.jpg`/`.jpeg` (any case), as `image` picks it from the name, and that it
/// is none of the command's `inputs`.
pub fn image_out(flag: &'static str, path: &Path, inputs: &[(&str, &Path)]) -> Result<Output, CmdError> {
    match image::ImageFormat::from_path(path) {
        Ok(image::ImageFormat::Png | image::ImageFormat::Jpeg) => Ok(Output::new(flag, path, inputs)?),
        _ => Err(CmdError::BadArg {
            flag,
            value: path.display().to_string(),
            reason: "must end in .png, .jpg or .jpeg (the image formats dmfb writes)".into(),
        }),
    }
}

/// Encodes `img` in the format its name gives (PNG or JPEG) and writes it to `out` whole.
pub fn save_image(out: &Output, img: &image::RgbImage) -> Result<(), CmdError> {
    let format = image::ImageFormat::from_path(out.path()).unwrap_or(image::ImageFormat::Png);
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format).map_err(CmdError::image(out.path()))?;
    Ok(out.write_bytes(bytes.get_ref())?)
}

/// Refuses a list of electrodes given by a repeatable flag (`flag`) unless each is an electrode
/// of `profile`'s chip and none is named twice: a repeated coordinate is a slip, and the frame
/// or picture it makes would not be the one the operator counts.
pub fn check_electrodes(flag: &'static str, coords: &[Coord], profile: &Profile) -> Result<(), CmdError> {
    let grid = profile.grid();
    if let Some(c) = coords.iter().find(|c| !grid.is_electrode(**c)) {
        return Err(CmdError::NotAnElectrode {
            flag,
            at: *c,
            chip: profile.name.clone(),
        });
    }
    if let Some(c) = coords
        .iter()
        .enumerate()
        .find_map(|(k, c)| coords[..k].contains(c).then_some(c))
    {
        return Err(CmdError::BadArg {
            flag,
            value: c.to_string(),
            reason: "named twice; name each electrode once".into(),
        });
    }
    Ok(())
}

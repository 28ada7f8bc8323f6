//! Edits of a profile file that keep its comments and layout (toml_edit): a study's fitted wear
//! law written into `[simulator]`, the console's nudged camera corners into `[camera]`. The
//! edited text must load as a profile before it replaces the file, and it replaces it in one
//! rename, so a refused or interrupted edit loses nothing.

use super::{Profile, ProfileError};
use std::path::Path;

/// Sets `[simulator]`'s `tau_range`, `c_range` and `degradation = "continuous"` in the profile at
/// `path`, leaving every other line as it was; returns the profile as it now loads.
pub fn write_wear_law(path: &Path, tau_range: [f64; 2], c_range: [f64; 2]) -> Result<Profile, ProfileError> {
    edit_file(path, |doc, file| {
        let section = table(doc, "simulator", file)?;
        let pair = |r: [f64; 2], digits: i32| {
            let round = |v: f64| (v * 10f64.powi(digits)).round() / 10f64.powi(digits);
            toml_edit::value(toml_edit::Array::from_iter([round(r[0]), round(r[1])]))
        };
        section.insert("tau_range", pair(tau_range, 4));
        section.insert("c_range", pair(c_range, 1));
        section.insert("degradation", toml_edit::value("continuous"));
        Ok(())
    })
}

/// Sets `[camera]`'s `corners` (rounded to 0.1 px) and `resolution` in the profile at `path`,
/// creating the section with `device = "/dev/video0"` when it has none, leaving every other
/// line as it was; returns the profile as it now loads.
pub fn write_camera_corners(
    path: &Path,
    corners: [[f64; 2]; 4],
    resolution: [u32; 2],
) -> Result<Profile, ProfileError> {
    edit_file(path, |doc, file| {
        let section = table(doc, "camera", file)?;
        if !section.contains_key("device") {
            section.insert("device", toml_edit::value("/dev/video0"));
        }
        let round = |v: f64| (v * 10.0).round() / 10.0;
        let points = corners
            .iter()
            .map(|c| toml_edit::Array::from_iter([round(c[0]), round(c[1])]));
        section.insert("corners", toml_edit::value(toml_edit::Array::from_iter(points)));
        let size = toml_edit::Array::from_iter(resolution.map(i64::from));
        section.insert("resolution", toml_edit::value(size));
        Ok(())
    })
}

/// The table `key` of `doc`, created when missing; an error naming `file` when it is not a table.
fn table<'d>(
    doc: &'d mut toml_edit::DocumentMut,
    key: &str,
    file: &str,
) -> Result<&'d mut dyn toml_edit::TableLike, ProfileError> {
    doc.entry(key)
        .or_insert_with(toml_edit::table)
        .as_table_like_mut()
        .ok_or_else(|| ProfileError::Parse {
            file: file.to_string(),
            message: format!("`{key}` is not a table"),
        })
}

/// Reads the profile at `path`, applies `edit` to its document, checks that the result loads as
/// a profile, and replaces the file in one rename; a refused edit leaves the file as it was.
fn edit_file(
    path: &Path,
    edit: impl FnOnce(&mut toml_edit::DocumentMut, &str) -> Result<(), ProfileError>,
) -> Result<Profile, ProfileError> {
    let file = path.display().to_string();
    let io = |source| ProfileError::Io {
        file: file.clone(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| ProfileError::Parse {
        file: file.clone(),
        message: e.to_string().trim_end().to_string(),
    })?;
    edit(&mut doc, &file)?;
    let edited = doc.to_string();
    let profile = Profile::from_toml(&edited, &file)?;
    crate::files::write_via(path, |tmp| std::fs::write(tmp, &edited)).map_err(io)?;
    Ok(profile)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn copy_of(name: &str) -> std::path::PathBuf {
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles").join(name);
        let to = std::env::temp_dir().join(format!("dmfb-edit-{}-{name}", std::process::id()));
        std::fs::copy(from, &to).expect("copy");
        to
    }

    #[test]
    fn the_law_is_written_and_the_comments_kept() {
        let path = copy_of("study-6x6.toml");
        let before = std::fs::read_to_string(&path).expect("read");
        let p = write_wear_law(&path, [0.58, 0.6149], [600.0, 600.0]).expect("edit");
        let after = std::fs::read_to_string(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        assert_eq!(p.simulator.tau_range, [0.58, 0.6149]);
        assert!(after.starts_with("# A simulated 6x6 chip"), "{after}");
        assert_eq!(before.lines().count(), after.lines().count());
        assert!(after.contains("move_model = \"source\""));
    }

    #[test]
    fn a_law_the_profile_refuses_leaves_the_file_as_it_was() {
        let path = copy_of("sim-5x5.toml");
        let before = std::fs::read_to_string(&path).expect("read");
        let e = write_wear_law(&path, [0.0, 0.7], [500.0, 800.0]).expect_err("tau 0");
        let after = std::fs::read_to_string(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        assert!(e.to_string().contains("simulator.tau_range"), "{e}");
        assert_eq!(before, after);
    }

    #[test]
    fn nudged_corners_are_written_into_camera_and_the_comments_kept() {
        let path = copy_of("sim-10x10.toml");
        let before = std::fs::read_to_string(&path).expect("read");
        let corners = [[10.04, 20.0], [300.0, 21.0], [301.0, 250.0], [11.0, 249.96]];
        let p = write_camera_corners(&path, corners, [640, 480]).expect("edit");
        let after = std::fs::read_to_string(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        let cam = p.camera.expect("a [camera] section");
        assert_eq!(
            cam.corners,
            [[10.0, 20.0], [300.0, 21.0], [301.0, 250.0], [11.0, 250.0]]
        );
        assert_eq!((cam.resolution, cam.device.as_str()), ([640, 480], "/dev/video0"));
        let first = before.lines().next().expect("a first line");
        assert!(first.starts_with('#') && after.starts_with(first), "{after}");
    }
}

//! Loading a hand by bundled name or from any URDF (+ optional mapping).

use std::path::Path;

use anyhow::{Context, Result, bail};
use retarget::{FingerMapping, Hand, HandModel, bundled};

/// Where a hand comes from.
#[derive(Clone, Debug)]
pub enum HandSource<'a> {
    Bundled(&'a str),
    Urdf {
        urdf: &'a Path,
        mapping: Option<&'a Path>,
    },
}

pub fn load(source: &HandSource<'_>) -> Result<Hand> {
    match source {
        HandSource::Bundled(name) => {
            let Some(b) = bundled::find(name) else {
                let names: Vec<&str> = bundled::HANDS.iter().map(|h| h.name).collect();
                bail!(
                    "unknown hand '{name}'; bundled hands are: {}",
                    names.join(", ")
                );
            };
            b.load()
                .with_context(|| format!("loading bundled hand '{name}'"))
        }
        HandSource::Urdf { urdf, mapping } => {
            let model = HandModel::from_urdf_file(urdf)
                .with_context(|| format!("loading URDF {}", urdf.display()))?;
            let mapping_file = match mapping {
                Some(m) => Some(
                    FingerMapping::from_toml_file(m)
                        .with_context(|| format!("loading finger mapping {}", m.display()))?,
                ),
                None => None,
            };
            let label = mapping.unwrap_or(urdf);
            // Named by the file's stem, as records name it; the family
            // follows the name unless the mapping names one.
            let name = urdf
                .file_stem()
                .map_or_else(|| model.name.clone(), |s| s.to_string_lossy().into_owned());
            Ok(Hand::new(model, mapping_file.as_ref(), label)
                .with_context(|| format!("finding the fingers of {}", urdf.display()))?
                .with_name(name))
        }
    }
}

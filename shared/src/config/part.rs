//! `config/parts/*.toml`: the part catalog. A part is either one of the paper's parametric
//! models (its Table I) or a user mesh (STL/OBJ) with its length unit and mass.

use super::{Check, ConfigError, load_toml};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The length unit a mesh file was exported in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LengthUnit {
    /// Metres.
    #[serde(rename = "m")]
    Metre,
    /// Centimetres.
    #[serde(rename = "cm")]
    Centimetre,
    /// Millimetres (most CAD exports).
    #[serde(rename = "mm")]
    Millimetre,
    /// Inches.
    #[serde(rename = "in")]
    Inch,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn to_metres(self) -> f64 {
        match self {
            LengthUnit::Metre => 1.0,
            LengthUnit::Centimetre => 0.01,
            LengthUnit::Millimetre => 0.001,
            LengthUnit::Inch => 0.0254,
        }
    }
}

/// How the part's geometry is made. Parametric models are built by the planner to the
/// part's `size_mm`; their parameters shape the details.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PartModel {
    /// (a) A sprocket: a toothed disc with a hub and a bore.
    Sprocket {
        /// Number of teeth.
        teeth: u32,
        /// Bore diameter, mm.
        bore_mm: f64,
    },
    /// (b) A bearing holder: a square flange with a round boss.
    BearingHolder {
        /// Flange thickness, mm.
        flange_thickness_mm: f64,
        /// Bore diameter, mm.
        bore_mm: f64,
    },
    /// (c) A timing pulley with two flanges and a bore.
    TimingPulley {
        /// Number of teeth.
        teeth: u32,
        /// Thickness of each flange, mm.
        flange_thickness_mm: f64,
        /// Bore diameter, mm.
        bore_mm: f64,
    },
    /// (d) A terminal block: a box with a row of screw wells.
    TerminalBlock {
        /// Number of poles (screw wells).
        poles: u32,
    },
    /// (e), (j) An L-bracket.
    LBracket {
        /// Plate thickness, mm.
        thickness_mm: f64,
    },
    /// (f) An idler pulley: a disc with a bore.
    IdlerPulley {
        /// Bore diameter, mm.
        bore_mm: f64,
    },
    /// (g) A shaft: a cylinder.
    Shaft,
    /// (h) A geared DC motor: a cylinder with a gearbox and an output shaft.
    GearedMotor {
        /// Output shaft diameter, mm.
        shaft_diameter_mm: f64,
        /// Output shaft length, mm.
        shaft_length_mm: f64,
    },
    /// (i) A round-belt pulley: a disc with a V groove and a bore.
    RoundBeltPulley {
        /// Groove depth, mm.
        groove_depth_mm: f64,
        /// Bore diameter, mm.
        bore_mm: f64,
    },
    /// A user mesh (binary or ASCII STL, or OBJ).
    Mesh {
        /// The mesh file, relative to the part's TOML file.
        file: PathBuf,
        /// The mesh's length unit.
        unit: LengthUnit,
    },
}

/// One part of the catalog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartConfig {
    /// The catalog id (the paper's letter for its ten parts).
    pub id: String,
    /// A human name.
    pub name: String,
    /// Mass, g.
    pub mass_g: f64,
    /// Bounding box W × L × H, mm (the paper's Table I). A mesh's own size must match it within
    /// 5 % when given; parametric models are built to it.
    pub size_mm: Option<[f64; 3]>,
    /// Overrides the centre of mass computed from the geometry, part frame, mm (e.g. a glued
    /// marker shifts it).
    #[serde(default)]
    pub com_override_mm: Option<[f64; 3]>,
    /// The geometry.
    pub model: PartModel,
    /// The file this entry was loaded from (named in errors about the part).
    #[serde(skip)]
    pub source: PathBuf,
}

impl PartConfig {
    /// Loads and validates one part file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let mut part: PartConfig = load_toml(path)?;
        part.validate(path)?;
        part.source = path.to_path_buf();
        if let PartModel::Mesh { file, .. } = &mut part.model
            && file.is_relative()
        {
            *file = path.parent().unwrap_or(Path::new(".")).join(&*file);
        }
        Ok(part)
    }

    /// Checks the values; `file` is named in errors.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check::new(file);
        c.that(
            !self.id.is_empty()
                && self.id.len() <= 32
                && self
                    .id
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_'),
            "id",
            format!("{:?}", self.id),
            "must be 1 to 32 characters of a-z, A-Z, 0-9, '-' or '_'",
        )?;
        c.positive("mass_g", self.mass_g)?;
        if let Some(size) = &self.size_mm {
            c.positive_all("size_mm", size)?;
        }
        if let Some(com) = &self.com_override_mm {
            c.finite_all("com_override_mm", com)?;
        }
        let positive = |field: &str, v: f64| c.positive(&format!("model.{field}"), v);
        match &self.model {
            PartModel::Sprocket { teeth, bore_mm }
            | PartModel::TimingPulley { teeth, bore_mm, .. } => {
                c.that(*teeth >= 3, "model.teeth", teeth, "must be at least 3")?;
                positive("bore_mm", *bore_mm)?;
            }
            PartModel::BearingHolder {
                flange_thickness_mm,
                bore_mm,
            } => {
                positive("flange_thickness_mm", *flange_thickness_mm)?;
                positive("bore_mm", *bore_mm)?;
            }
            PartModel::TerminalBlock { poles } => {
                c.that(*poles >= 1, "model.poles", poles, "must be at least 1")?;
            }
            PartModel::LBracket { thickness_mm } => positive("thickness_mm", *thickness_mm)?,
            PartModel::IdlerPulley { bore_mm } => positive("bore_mm", *bore_mm)?,
            PartModel::Shaft => {}
            PartModel::GearedMotor {
                shaft_diameter_mm,
                shaft_length_mm,
            } => {
                positive("shaft_diameter_mm", *shaft_diameter_mm)?;
                positive("shaft_length_mm", *shaft_length_mm)?;
            }
            PartModel::RoundBeltPulley {
                groove_depth_mm,
                bore_mm,
            } => {
                positive("groove_depth_mm", *groove_depth_mm)?;
                positive("bore_mm", *bore_mm)?;
            }
            PartModel::Mesh { file: mesh, .. } => {
                let resolved = file.parent().unwrap_or(Path::new(".")).join(mesh);
                c.that(
                    resolved.is_file(),
                    "model.file",
                    mesh.display(),
                    "no such mesh file (paths are relative to the part's TOML file)",
                )?;
            }
        }
        if !matches!(self.model, PartModel::Mesh { .. }) {
            c.that(
                self.size_mm.is_some(),
                "size_mm",
                "(missing)",
                "a parametric model needs its W x L x H",
            )?;
        }
        Ok(())
    }

    /// Mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_g * 1e-3
    }
}

/// The part catalog: every `*.toml` of a folder, ordered by id.
#[derive(Debug, Clone, PartialEq)]
pub struct PartCatalog {
    /// The parts.
    pub parts: Vec<PartConfig>,
}

impl PartCatalog {
    /// Loads every `*.toml` in `dir`; ids must be unique.
    pub fn load_dir(dir: &Path) -> Result<Self, ConfigError> {
        let entries = std::fs::read_dir(dir)
            .map_err(|source| ConfigError::read(dir, source, "run from the repository root"))?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        let mut parts: Vec<PartConfig> = Vec::with_capacity(files.len());
        for file in &files {
            let part = PartConfig::load(file)?;
            if parts.iter().any(|p| p.id == part.id) {
                return Err(ConfigError::Invalid {
                    file: file.clone(),
                    field: "id".into(),
                    value: format!("{:?}", part.id),
                    reason: "another part of the catalog has the same id".into(),
                });
            }
            parts.push(part);
        }
        parts.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(Self { parts })
    }

    /// The part with `id`.
    pub fn get(&self, id: &str) -> Option<&PartConfig> {
        self.parts.iter().find(|p| p.id == id)
    }

    /// The ids a `--parts` option names: `all` (the catalog's order) or a comma-separated list;
    /// an unknown id is an error listing the known ones.
    pub fn select(&self, spec: &str) -> Result<Vec<String>, String> {
        let ids: Vec<String> = if spec == "all" {
            self.parts.iter().map(|p| p.id.clone()).collect()
        } else {
            spec.split(',').map(|s| s.trim().to_string()).collect()
        };
        if let Some(bad) = ids.iter().find(|id| self.get(id).is_none()) {
            let known: Vec<&str> = self.parts.iter().map(|p| p.id.as_str()).collect();
            return Err(format!(
                "--parts: no part {bad:?} in the catalog (known: {})",
                known.join(", ")
            ));
        }
        if ids.is_empty() {
            return Err("--parts: no part named".into());
        }
        Ok(ids)
    }
}

/// One part named on a command line (`--parts`): a catalog id, a part's TOML file, or a bare
/// mesh with its mass, `mesh:FILE@MASSg` (millimetres; a TOML gives other units).
#[derive(Debug, Clone, PartialEq)]
pub enum PartSpec {
    /// A catalog id.
    Catalog(String),
    /// A part file.
    Toml(PathBuf),
    /// A mesh file, its mass (g) and unit.
    Mesh {
        /// The file.
        file: PathBuf,
        /// Mass, g.
        mass_g: f64,
        /// Length unit.
        unit: LengthUnit,
    },
}

impl PartSpec {
    /// Parses one item of `--parts`.
    pub fn parse(item: &str) -> Result<Self, String> {
        let item = item.trim();
        if let Some(rest) = item.strip_prefix("mesh:") {
            let bad = || {
                format!(
                    "--parts {item:?}: a mesh is mesh:FILE@MASSg (e.g. \
                     mesh:tests/data/o2ac-meshes/13_MBGA30-2.stl@32g, millimetres)"
                )
            };
            let (file, mass) = rest.rsplit_once('@').ok_or_else(bad)?;
            let mass_g: f64 = mass
                .strip_suffix('g')
                .ok_or_else(bad)?
                .parse()
                .map_err(|_| bad())?;
            if file.is_empty() {
                return Err(bad());
            }
            return Ok(Self::Mesh {
                file: file.into(),
                mass_g,
                unit: LengthUnit::Millimetre,
            });
        }
        if item.ends_with(".toml") {
            return Ok(Self::Toml(item.into()));
        }
        Ok(Self::Catalog(item.to_string()))
    }

    /// The validated part entry, a catalog id looked up in `catalog`.
    pub fn config(&self, catalog: &PartCatalog) -> Result<PartConfig, String> {
        match self {
            Self::Catalog(id) => catalog.get(id).cloned().ok_or_else(|| {
                let known: Vec<&str> = catalog.parts.iter().map(|p| p.id.as_str()).collect();
                format!(
                    "--parts: no part {id:?} in the catalog (known: {}; or a part's TOML file, \
                     or mesh:FILE@MASSg)",
                    known.join(", ")
                )
            }),
            Self::Toml(path) => PartConfig::load(path).map_err(|e| e.to_string()),
            Self::Mesh { file, mass_g, unit } => {
                PartConfig::from_mesh(file, *mass_g, *unit, Path::new("--mass-g"))
                    .map_err(|e| e.to_string())
            }
        }
    }

    /// How `planner plan` is told this part.
    pub fn planner_args(&self) -> Vec<String> {
        match self {
            Self::Catalog(id) => vec!["--part".into(), id.clone()],
            Self::Toml(path) => vec!["--part".into(), path.display().to_string()],
            Self::Mesh { file, mass_g, unit } => vec![
                "--mesh".into(),
                file.display().to_string(),
                "--mass-g".into(),
                mass_g.to_string(),
                "--unit".into(),
                unit.abbreviation().into(),
            ],
        }
    }
}

impl LengthUnit {
    /// As in a part file and on the command line: m, cm, mm or in.
    pub fn abbreviation(self) -> &'static str {
        match self {
            LengthUnit::Metre => "m",
            LengthUnit::Centimetre => "cm",
            LengthUnit::Millimetre => "mm",
            LengthUnit::Inch => "in",
        }
    }
}

impl PartConfig {
    /// A bare mesh as a part: its id from the file's name (characters other than a-z, A-Z,
    /// 0-9 and '-' as '_', at most 32), its mass and unit; `origin` (the flag that gave the
    /// mass) is named in errors.
    pub fn from_mesh(
        file: &Path,
        mass_g: f64,
        unit: LengthUnit,
        origin: &Path,
    ) -> Result<Self, ConfigError> {
        let id: String = file
            .file_stem()
            .and_then(|s| s.to_str())
            .map(|s| {
                s.chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '-' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .take(32)
                    .collect()
            })
            .unwrap_or_else(|| "mesh".into());
        let cfg = PartConfig {
            id,
            name: file.display().to_string(),
            mass_g,
            size_mm: None,
            com_override_mm: None,
            model: PartModel::Mesh {
                file: file.to_path_buf(),
                unit,
            },
            source: file.to_path_buf(),
        };
        cfg.validate(origin)?;
        Ok(cfg)
    }
}

impl PartCatalog {
    /// The parts `--parts` names: `all` (the catalog), or a comma-separated list of catalog
    /// ids, part TOMLs, folders of part TOMLs and `mesh:FILE@MASSg`; each with its entry, no
    /// id twice.
    pub fn select_specs(&self, spec: &str) -> Result<Vec<(PartSpec, PartConfig)>, String> {
        let mut specs: Vec<PartSpec> = Vec::new();
        if spec.trim() == "all" {
            specs.extend((self.parts.iter()).map(|p| PartSpec::Catalog(p.id.clone())));
        } else {
            for item in spec.split(',').filter(|s| !s.trim().is_empty()) {
                let dir = Path::new(item.trim());
                if dir.is_dir() {
                    let parts = PartCatalog::load_dir(dir).map_err(|e| e.to_string())?;
                    specs.extend(parts.parts.into_iter().map(|p| PartSpec::Toml(p.source)));
                } else {
                    specs.push(PartSpec::parse(item)?);
                }
            }
        }
        if specs.is_empty() {
            return Err("--parts: no part named".into());
        }
        let mut out: Vec<(PartSpec, PartConfig)> = Vec::with_capacity(specs.len());
        for s in specs {
            let cfg = s.config(self)?;
            if out.iter().any(|(_, c)| c.id == cfg.id) {
                return Err(format!("--parts: part {:?} named twice", cfg.id));
            }
            out.push((s, cfg));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    #[test]
    fn parts_are_named_by_id_toml_folder_or_mesh_and_bad_names_say_how() {
        let catalog = PartCatalog::load_dir(&root().join("config/parts")).unwrap();
        let meshes = root().join("tests/data/o2ac-meshes");
        let spec = format!(
            "g, {}, mesh:{}@45g",
            meshes.join("parts").display(),
            meshes.join("08_KZAF1075NA4WA55GA20AA0.stl").display()
        );
        let got = catalog.select_specs(&spec).unwrap();
        let ids: Vec<&str> = got.iter().map(|(_, c)| c.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "g",
                "o2ac-04",
                "o2ac-05",
                "o2ac-07",
                "o2ac-08",
                "o2ac-11",
                "o2ac-13",
                "08_KZAF1075NA4WA55GA20AA0"
            ]
        );
        let (mesh, cfg) = &got[7];
        assert_eq!(cfg.mass_g, 45.0);
        assert_eq!(
            mesh.planner_args()[..2],
            [
                "--mesh".to_string(),
                meshes
                    .join("08_KZAF1075NA4WA55GA20AA0.stl")
                    .display()
                    .to_string()
            ]
        );
        assert_eq!(got[0].0.planner_args(), ["--part", "g"]);
        assert_eq!(
            catalog.select_specs("all").unwrap().len(),
            catalog.parts.len()
        );
        for (bad, says) in [
            ("z", "no part \"z\" in the catalog"),
            ("mesh:x.stl", "mesh:FILE@MASSg"),
            ("mesh:x.stl@12", "mesh:FILE@MASSg"),
            ("mesh:@12g", "mesh:FILE@MASSg"),
            ("g,g", "named twice"),
            ("", "no part named"),
        ] {
            let e = catalog.select_specs(bad).unwrap_err();
            assert!(e.contains(says), "{bad:?}: {e}");
        }
        let e = catalog.select_specs("mesh:no/such.stl@12g").unwrap_err();
        assert!(e.contains("no/such.stl") && e.contains("model.file"), "{e}");
        let e = catalog
            .select_specs(&format!(
                "mesh:{}@-3g",
                meshes.join("08_KZAF1075NA4WA55GA20AA0.stl").display()
            ))
            .unwrap_err();
        assert!(e.contains("--mass-g") && e.contains("mass_g"), "{e}");
    }
}

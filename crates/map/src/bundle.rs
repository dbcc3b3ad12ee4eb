//! The integrated navigation map on disk: a folder with `storey-map.toml` (floors in
//! order with names, elevations, optional point-cloud files and `T_B←M_k`, the graph
//! file and the projection origin), the clouds and the OSM graph. Everything storey
//! writes here it reads back unchanged.

use crate::error::{Error, Result};
use crate::floor_stack::{FloorInput, FloorStack, StackOptions, merge, stack_floors};
use crate::graph::{Graph, NodeKind};
use crate::osm::{read_osm, write_osm};
use crate::osm_graph::{Projection, graph_from_osm, osm_from_graph};
use crate::render::{png_bytes, render_floor, render_floor_svg, render_side};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The manifest's file name.
pub const MANIFEST: &str = "storey-map.toml";

/// One floor of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FloorEntry {
    /// The building's name for the floor (matches the graph's `level:ref` / level).
    pub name: String,
    /// Floor elevation above the building datum (m).
    pub elevation_m: f64,
    /// Point-cloud map of the floor in its own frame `M_k` (relative to the folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloud: Option<String>,
    /// `T_B←M_k`, row-major 4x4: the floor's frame in the building frame (stacking, eq. 1).
    #[serde(rename = "T_B_M")]
    pub t_b_m: [[f64; 4]; 4],
    /// Areas this floor shares with adjacent floors, `[xmin, ymin, zmin, xmax, ymax, zmax]`
    /// in `M_k` (what `storey map build` registers on).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shared: Vec<[f64; 6]>,
    /// Why stacking did not accept this floor's `T_B_M` (kept only when the stack was
    /// written with failed floors allowed): the transform is then the best guess, not a
    /// converged registration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stack_warning: Option<String>,
}

/// The projection entry of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProjectionEntry {
    /// Always `equirectangular` (see [`Projection`]).
    pub method: String,
    /// Origin latitude (degrees).
    pub lat0: f64,
    /// Origin longitude (degrees).
    pub lon0: f64,
}

/// `storey-map.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Manifest format version (1).
    pub format: u32,
    /// The OSM graph file (relative to the folder).
    pub graph: String,
    /// Projection of the graph's lat/lon into the floors' frames.
    pub projection: ProjectionEntry,
    /// Floors, lowest first.
    pub floors: Vec<FloorEntry>,
}

/// A loaded bundle.
#[derive(Clone, Debug)]
pub struct Bundle {
    /// The folder.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
    /// The graph, floor elevations from the manifest.
    pub graph: Graph,
}

impl Manifest {
    /// Parses and checks a manifest's text (`src` names it in errors): the projection, and
    /// every floor's `T_B_M` a rigid transform.
    pub fn parse(text: &str, src: &str) -> Result<Manifest> {
        let manifest: Manifest =
            toml::from_str(text).map_err(|e| Error::Parse { file: src.to_owned(), message: e.to_string() })?;
        if manifest.projection.method != "equirectangular" {
            return Err(Error::Element {
                file: src.to_owned(),
                element: "projection.method".into(),
                message: format!("`{}` is not supported (equirectangular)", manifest.projection.method),
            });
        }
        for f in &manifest.floors {
            if let Err(why) = rigid(&f.t_b_m) {
                return Err(Error::Element {
                    file: src.to_owned(),
                    element: format!("floor {} T_B_M", f.name),
                    message: why,
                });
            }
        }
        Ok(manifest)
    }
}

fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<()> {
    let toml =
        toml::to_string_pretty(manifest).map_err(|e| Error::Parse { file: MANIFEST.into(), message: e.to_string() })?;
    write_file(&dir.join(MANIFEST), toml.as_bytes())
}

const IDENTITY: [[f64; 4]; 4] =
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |reason| Error::Io { path: path.to_owned(), reason }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    storey_cloud::write_atomic(path, bytes)
        .map_err(|e| Error::Io { path: path.to_owned(), reason: std::io::Error::other(e.to_string()) })
}

impl Bundle {
    /// Writes `graph` as a new bundle in `dir` (created), with identity floor transforms
    /// and no clouds; `osm_text` keeps an imported OSM file byte for byte instead of
    /// regenerating it.
    pub fn create(dir: &Path, graph: &Graph, projection: Projection, osm_text: Option<&str>) -> Result<Bundle> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let graph_file = "graph.osm";
        let text = match osm_text {
            Some(t) => t.to_owned(),
            None => write_osm(&osm_from_graph(graph, &projection)),
        };
        write_file(&dir.join(graph_file), text.as_bytes())?;
        let manifest = Manifest {
            format: 1,
            graph: graph_file.into(),
            projection: ProjectionEntry {
                method: "equirectangular".into(),
                lat0: projection.lat0,
                lon0: projection.lon0,
            },
            floors: graph
                .floors
                .iter()
                .map(|f| FloorEntry {
                    name: f.name.clone(),
                    elevation_m: f.elevation_m,
                    cloud: None,
                    t_b_m: IDENTITY,
                    shared: Vec::new(),
                    stack_warning: None,
                })
                .collect(),
        };
        write_manifest(dir, &manifest)?;
        Bundle::load(dir)
    }

    /// The cloud of floor `name` in its own frame (invalid points dropped), if it has one.
    pub fn floor_cloud(&self, name: &str) -> Result<Option<Vec<storey_cloud::Point>>> {
        let Some(file) = self.manifest.floors.iter().find(|f| f.name == name).and_then(|f| f.cloud.as_ref()) else {
            return Ok(None);
        };
        let path = self.dir.join(file);
        let cloud = storey_cloud::read(&path).map_err(|e| Error::Element {
            file: path.display().to_string(),
            element: format!("floor {name}"),
            message: e.to_string(),
        })?;
        Ok(Some(storey_cloud::remove_invalid(&cloud, 0.0, f32::INFINITY).into_points()))
    }

    /// Writes `floor_<name>.png` and `floor_<name>.svg` (the same view with node names) for
    /// every floor and, when floors have clouds, `side.png`
    /// (the stacked building seen from the side) into `out`; returns the files written.
    pub fn render(&self, out: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(out).map_err(io(out))?;
        let mut files = Vec::new();
        let mut side = Vec::new();
        for (k, fl) in self.graph.floors.iter().enumerate() {
            let cloud = self.floor_cloud(&fl.name)?.unwrap_or_default();
            let thin = if cloud.is_empty() {
                cloud
            } else {
                storey_cloud::voxel_downsample(&cloud, 0.05).map_err(|e| Error::Element {
                    file: fl.name.clone(),
                    element: "cloud".into(),
                    message: e.to_string(),
                })?
            };
            let path = out.join(format!("floor_{}.png", fl.name));
            write_file(&path, &png_bytes(&render_floor(&self.graph, k, &thin))?)?;
            files.push(path);
            let path = out.join(format!("floor_{}.svg", fl.name));
            write_file(&path, render_floor_svg(&self.graph, k, &thin).as_bytes())?;
            files.push(path);
            if let Some(entry) = self.manifest.floors.iter().find(|f| f.name == fl.name)
                && !thin.is_empty()
            {
                let m = nalgebra::Matrix4::from_fn(|r, c| entry.t_b_m[r][c]);
                side.push(
                    thin.iter()
                        .map(|p| {
                            let q = m * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
                            [q.x as f32, q.y as f32, q.z as f32]
                        })
                        .collect(),
                );
            }
        }
        if !side.is_empty() {
            let path = out.join("side.png");
            write_file(&path, &png_bytes(&render_side(&side))?)?;
            files.push(path);
        }
        Ok(files)
    }

    /// Stacks the floors that have clouds (eq. 1), stores each `T_B←M_k` in the manifest
    /// and writes the merged building cloud `building.pcd` (voxel `merge_voxel_m`). A floor
    /// whose registration failed or missed the score is an error and nothing is written,
    /// unless `options.allow_failed_floors`: then its entry keeps the warning.
    pub fn build(&mut self, options: &StackOptions, merge_voxel_m: f32) -> Result<Vec<FloorStack>> {
        let mut inputs = Vec::new();
        for f in self.manifest.floors.iter().filter(|f| f.cloud.is_some()) {
            let path = self.dir.join(f.cloud.as_deref().unwrap_or_default());
            let cloud = storey_cloud::read(&path).map_err(|e| Error::Element {
                file: path.display().to_string(),
                element: format!("floor {}", f.name),
                message: e.to_string(),
            })?;
            inputs.push(FloorInput {
                name: f.name.clone(),
                cloud: storey_cloud::remove_invalid(&cloud, 0.0, f32::INFINITY).into_points(),
                z_bias_m: f.elevation_m,
                shared: f.shared.clone(),
                guess: None,
                anchors: self.anchors(&f.name),
            });
        }
        let stacks = stack_floors(&inputs, options)?;
        if !options.allow_failed_floors
            && let Some(s) = stacks.iter().find(|s| s.warning.is_some())
        {
            return Err(Error::Element {
                file: self.dir.join(MANIFEST).display().to_string(),
                element: format!("floor {}", s.name),
                message: format!("stacking failed, nothing written: {}", s.warning.as_deref().unwrap_or_default()),
            });
        }
        for s in &stacks {
            if let Some(f) = self.manifest.floors.iter_mut().find(|f| f.name == s.name) {
                f.t_b_m = storey_cloud::pose::to_rows(&s.t_b_m);
                f.stack_warning = s.warning.clone();
            }
        }
        if !inputs.is_empty() {
            let merged = merge(&inputs, &stacks, merge_voxel_m)?;
            let path = self.dir.join("building.pcd");
            storey_cloud::write(&path, &storey_cloud::PointCloud::from_points(merged), storey_cloud::Encoding::Binary)
                .map_err(|e| Error::Element {
                    file: path.display().to_string(),
                    element: "merged cloud".into(),
                    message: e.to_string(),
                })?;
        }
        write_manifest(&self.dir, &self.manifest)?;
        Ok(stacks)
    }

    /// Points of floor `name` that stand at the same place on every floor, which seeds
    /// stacking: each car's stop (keyed `car CAR`, from the graph's data) and its hall
    /// (`hall CAR`); and any other node named `SOMETHING@FLOOR` (a stair landing
    /// `stairs@3`), keyed `SOMETHING` (`docs/osm-tagging.md`).
    fn anchors(&self, name: &str) -> Vec<(String, [f64; 2])> {
        let g = &self.graph;
        let Some(k) = g.floor(name) else { return Vec::new() };
        // By node index, whatever gave the key: the same points in the same order give the
        // same guess to the last bit.
        let mut keyed: Vec<(usize, String)> = Vec::new();
        for (i, n) in g.nodes.iter().enumerate().filter(|(_, n)| n.floor == k) {
            if let NodeKind::Elevator { car, .. } = &n.kind {
                keyed.push((i, format!("car {car}")));
                if let Some(h) = g.hall_of(i) {
                    keyed.push((h, format!("hall {car}")));
                }
            }
        }
        for (i, n) in g.nodes.iter().enumerate().filter(|(_, n)| n.floor == k) {
            if keyed.iter().any(|(j, _)| *j == i) {
                continue;
            }
            if let Some((key, floor)) = n.name.as_deref().and_then(|s| s.rsplit_once('@'))
                && floor == name
                && !key.is_empty()
            {
                keyed.push((i, key.to_owned()));
            }
        }
        keyed.sort_by_key(|(i, _)| *i);
        keyed.into_iter().map(|(i, key)| (key, g.nodes[i].position)).collect()
    }

    /// Loads a bundle folder, checking that every file it names exists.
    pub fn load(dir: &Path) -> Result<Bundle> {
        let path = dir.join(MANIFEST);
        let src = path.display().to_string();
        let text = storey_cloud::read_text(&path, 1 << 20).map_err(io(&path))?;
        let manifest = Manifest::parse(&text, &src)?;
        for f in &manifest.floors {
            if let Some(c) = &f.cloud
                && !dir.join(c).is_file()
            {
                return Err(Error::Element {
                    file: src.clone(),
                    element: format!("floor {}", f.name),
                    message: format!("cloud file {c} does not exist"),
                });
            }
        }
        let gpath = dir.join(&manifest.graph);
        let gsrc = gpath.display().to_string();
        let gtext = storey_cloud::read_text(&gpath, storey_cloud::MAX_TEXT_BYTES).map_err(io(&gpath))?;
        let proj = Projection { lat0: manifest.projection.lat0, lon0: manifest.projection.lon0 };
        let (mut graph, _) = graph_from_osm(&read_osm(&gtext, &gsrc)?, &gsrc, Some(proj))?;
        for fl in &mut graph.floors {
            match manifest.floors.iter().find(|f| f.name == fl.name) {
                Some(f) => fl.elevation_m = f.elevation_m,
                None => {
                    return Err(Error::Element {
                        file: src,
                        element: format!("floors (graph level {})", fl.name),
                        message: "the graph has a level the manifest does not list".into(),
                    });
                }
            }
        }
        Ok(Bundle { dir: dir.to_owned(), manifest, graph })
    }
}

/// Largest deviation from a rigid transform accepted in a manifest's `T_B_M` (rotation
/// rows orthonormal, determinant 1, last row 0 0 0 1): six decimals survive a text file.
pub const RIGID_TOLERANCE: f64 = 1e-6;

/// Checks that a row-major 4×4 is a rigid transform (within [`RIGID_TOLERANCE`]).
fn rigid(m: &[[f64; 4]; 4]) -> std::result::Result<(), String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("has a value that is not finite".into());
    }
    let bottom = [0.0, 0.0, 0.0, 1.0];
    if m[3].iter().zip(bottom).any(|(a, b)| (a - b).abs() > RIGID_TOLERANCE) {
        return Err(format!("last row {:?} is not [0, 0, 0, 1]", m[3]));
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[i][k] * m[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > RIGID_TOLERANCE {
                return Err(format!("rotation rows {i} and {j} are not orthonormal (dot product {dot:.9})"));
            }
        }
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if (det - 1.0).abs() > RIGID_TOLERANCE {
        return Err(format!("rotation has determinant {det:.9}, not 1 (a reflection)"));
    }
    Ok(())
}

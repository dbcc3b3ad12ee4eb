//! `storey map …`: import real maps into a bundle and check it (an adapter over storey-map).

use anyhow::{Result, bail};
use clap::Subcommand;
use serde_json::json;
use std::path::PathBuf;
use storey_map::{Bundle, NodeKind, Projection, StackOptions, graph_from_osm, read_osm, validate};

/// The `map` subcommands.
#[derive(Subcommand)]
pub enum MapCommand {
    /// Imports an Open-RMF `*.building.yaml` into a new bundle folder.
    ImportRmf {
        /// The building map.
        file: PathBuf,
        /// The bundle folder to write.
        out: PathBuf,
        /// Metres per pixel for levels drawn on an image without a measurement (otherwise
        /// such a level is an error).
        #[arg(long, value_name = "M_PER_PX")]
        scale: Option<f64>,
    },
    /// Imports an OpenStreetMap (JOSM) file into a new bundle folder, keeping the file as is.
    ImportOsm {
        /// The OSM XML file.
        file: PathBuf,
        /// The bundle folder to write.
        out: PathBuf,
    },
    /// Stacks the bundle's floor clouds (eq. 1): stores each T_B←M_k, writes building.pcd.
    Build {
        /// The bundle folder.
        dir: PathBuf,
        /// Voxel leaf of the merged building cloud (m).
        #[arg(long, default_value_t = 0.1)]
        voxel: f32,
        /// Write the stack even if a floor's registration failed (its T_B_M is then the
        /// guess, flagged in the manifest); otherwise that is an error and nothing is written.
        #[arg(long)]
        allow_failed_floors: bool,
        /// Stacking settings (TOML, the fields of `StackOptions`: score_threshold, voxel_m,
        /// [ndt_map], [ndt], [ndt.optimizer]); what it does not name keeps its default.
        #[arg(long, value_name = "FILE")]
        options: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Draws each floor (top view of its cloud with the graph, node kinds in colours) and the
    /// stacked building from the side, as PNG files.
    Render {
        /// The bundle folder.
        dir: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Checks a bundle: floors, elevator banks, and the graph's errors and warnings (exit 1 on errors).
    Check {
        /// The bundle folder.
        dir: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// One line about a written bundle.
fn summary(out: &std::path::Path, b: &Bundle) {
    let g = &b.graph;
    outln!("{}: {} floors, {} nodes, {} edges", out.display(), g.floors.len(), g.nodes.len(), g.edges.len());
}

/// Runs one `map` subcommand.
pub fn run(cmd: MapCommand) -> Result<()> {
    match cmd {
        MapCommand::ImportRmf { file, out, scale } => {
            let g = storey_map::import_rmf_file_with(&file, &storey_map::RmfOptions { scale_m_per_px: scale })?;
            summary(&out, &Bundle::create(&out, &g, Projection { lat0: 0.0, lon0: 0.0 }, None)?);
            Ok(())
        }
        MapCommand::ImportOsm { file, out } => {
            let text = storey_cloud::read_text(&file, storey_cloud::MAX_TEXT_BYTES)
                .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            let src = file.display().to_string();
            let (g, proj) = graph_from_osm(&read_osm(&text, &src)?, &src, None)?;
            if g.nodes.is_empty() {
                anyhow::bail!(
                    "{src}: no routable nodes ({} floors): nothing to import (see docs/osm-tagging.md for the tags storey reads)",
                    g.floors.len()
                );
            }
            summary(&out, &Bundle::create(&out, &g, proj, Some(&text))?);
            Ok(())
        }
        MapCommand::Check { dir, json } => check(&dir, json),
        MapCommand::Render { dir, out } => {
            for f in Bundle::load(&dir)?.render(&out)? {
                outln!("{}", f.display());
            }
            Ok(())
        }
        MapCommand::Build { dir, voxel, allow_failed_floors, options, json } => {
            let mut o = match &options {
                None => StackOptions::default(),
                Some(p) => {
                    let text =
                        storey_cloud::read_text(p, 1 << 20).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                    StackOptions::from_toml(&text, &p.display().to_string()).map_err(anyhow::Error::msg)?
                }
            };
            o.allow_failed_floors |= allow_failed_floors;
            let mut b = Bundle::load(&dir)?;
            let stacks = b.build(&o, voxel)?;
            let rows: Vec<_> = stacks
                .iter()
                .map(|s| {
                    let m = s.t_b_m.to_homogeneous();
                    let rows: Vec<[f64; 4]> = (0..4).map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]]).collect();
                    json!({"name": s.name, "T_B_M": rows, "score": s.score, "overlap_points": s.overlap_points, "warning": s.warning, "unrefined": s.unrefined})
                })
                .collect();
            if json {
                outln!("{}", json!({"floors": rows}));
            } else {
                for s in &stacks {
                    let t = s.t_b_m.translation.vector;
                    outln!(
                        "floor {:<6} t = ({:.3}, {:.3}, {:.3}) m  yaw {:.3} deg  score {:.4}  {} shared points{}",
                        s.name,
                        t.x,
                        t.y,
                        t.z,
                        s.t_b_m.rotation.euler_angles().2.to_degrees(),
                        s.score,
                        s.overlap_points,
                        s.warning.as_deref().map(|w| format!("  WARNING: {w}")).unwrap_or_default()
                            + &s.unrefined.as_deref().map(|u| format!("  (NDT only: {u})")).unwrap_or_default()
                    );
                }
            }
            Ok(())
        }
    }
}

fn check(dir: &std::path::Path, as_json: bool) -> Result<()> {
    let b = Bundle::load(dir)?;
    let g = &b.graph;
    let report = validate(g);
    let floors: Vec<_> = g
        .floors
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let on = |i: usize| g.nodes[i].floor.0 as usize == k;
            let nodes = (0..g.nodes.len()).filter(|&i| on(i)).count();
            let edges = g.edges.iter().filter(|e| on(e.from)).count();
            let destinations = (0..g.nodes.len()).filter(|&i| on(i) && matches!(g.nodes[i].kind, NodeKind::Destination { .. })).count();
            json!({"name": f.name, "elevation": f.elevation_m, "nodes": nodes, "edges": edges, "destinations": destinations})
        })
        .collect();
    let banks: Vec<_> = g
        .banks
        .iter()
        .map(|(id, fl)| json!({"id": id, "floors": fl.iter().map(|f| g.floors[f.0 as usize].name.clone()).collect::<Vec<_>>()}))
        .collect();
    if as_json {
        outln!(
            "{}",
            json!({"floors": floors, "elevator_banks": banks, "errors": report.errors, "warnings": report.warnings})
        );
    } else {
        for f in &floors {
            outln!(
                "floor {:<6} elevation {:>6.2} m  {:>4} nodes {:>4} edges {:>3} destinations",
                f["name"].as_str().unwrap_or(""),
                f["elevation"].as_f64().unwrap_or(0.0),
                f["nodes"],
                f["edges"],
                f["destinations"]
            );
        }
        for bk in &banks {
            outln!("elevator bank {} serves {}", bk["id"].as_str().unwrap_or(""), bk["floors"]);
        }
        report.warnings.iter().for_each(|w| outln!("warning: {w}"));
        report.errors.iter().for_each(|e| outln!("error: {e}"));
    }
    if !report.errors.is_empty() {
        bail!("{} error(s) in {}", report.errors.len(), dir.display());
    }
    Ok(())
}

//! `storey perceive`: what the robot's perception makes of one pose in the simulator — the
//! drivable region from both lasers, the elevator from the cameras' labels fused with the
//! LiDAR (and the mirror rule), the docking markers the cameras see — with PNGs of the four
//! camera images (labels overlaid) and of the cost grid with the region.

use anyhow::{Context, Result, bail};
use clap::Args;
use image::{Rgb, RgbImage};
use serde_json::json;
use std::path::PathBuf;
use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions, tag_pose};
use storey_perceive::elevator::{FusionOptions, MapContext, detect_elevator};
use storey_perceive::{DrivableOptions, DrivableRegion, OnnxSegmenter, Segmenter, drivable_region};
use storey_sim::{BuildingSpec, CameraImage, CameraModel, LaserModel, LidarModel, Sim};

/// `storey perceive` arguments.
#[derive(Args, Debug)]
pub struct PerceiveArgs {
    /// The building: B, A or a building spec file.
    #[arg(long, default_value = "B")]
    sim: String,
    /// The robot's pose: FLOOR@X,Y,YAW_DEG (building frame, m and degrees).
    #[arg(long, value_name = "FLOOR@X,Y,YAW_DEG")]
    at: String,
    /// Bring car CAR to this floor and hold its doors open first.
    #[arg(long, value_name = "CAR")]
    car_open: Option<String>,
    /// Keep the simulator's people (default: an empty building).
    #[arg(long)]
    people: bool,
    /// The segmentation the elevator detection reads: `truth` (the simulator's labels),
    /// `network` (storey's own ONNX network) or an ONNX file of yours
    /// (`storey_perceive::OnnxSegmenter`'s contract).
    #[arg(long, default_value = "truth", value_name = "truth|network|FILE.onnx")]
    segmenter: String,
    /// Where the PNGs go.
    #[arg(long, default_value = "storey-perceive")]
    out: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

fn pose(at: &str) -> Result<(String, [f64; 3])> {
    let Some((floor, rest)) = at.split_once('@') else {
        bail!("--at {at}: expected FLOOR@X,Y,YAW_DEG");
    };
    let v = crate::args::numbers(rest, "--at", "FLOOR@X,Y,YAW_DEG", 3, 3)?;
    Ok((floor.to_owned(), [v[0], v[1], v[2].to_radians()]))
}

/// The image with door pixels tinted red and the robot's reflection green.
fn overlay(img: &CameraImage) -> RgbImage {
    let mut out = RgbImage::new(img.width as u32, img.height as u32);
    for (i, px) in out.pixels_mut().enumerate() {
        let g = img.pixels[i];
        *px = match img.labels[i] {
            1 => Rgb([g / 2 + 110, g / 2, g / 2]),
            2 => Rgb([g / 2, g / 2 + 110, g / 2]),
            _ => Rgb([g, g, g]),
        };
    }
    out
}

/// The cost grid (gray by cost, black returns) with the region in green, 4 px a cell.
fn grid_png(r: &DrivableRegion) -> RgbImage {
    let (n, s) = (r.grid.side, 4u32);
    let mut out = RgbImage::new(n as u32 * s, n as u32 * s);
    let max = r.grid.cost.iter().copied().fold(0f32, f32::max).max(1e-6);
    for i in 0..n * n {
        let (ix, iy) = (i % n, i / n);
        let c = if r.grid.obstacle[i] {
            Rgb([0, 0, 0])
        } else if r.cells[i] {
            Rgb([90, 200, 90])
        } else if r.grid.cost[i] > 0.0 {
            let v = 230 - (150.0 * r.grid.cost[i] / max) as u8;
            Rgb([230, v, 80])
        } else {
            Rgb([235, 235, 235])
        };
        // Row 0 of the PNG is the grid's highest y (left of the robot); x forward is right.
        for dy in 0..s {
            for dx in 0..s {
                out.put_pixel(ix as u32 * s + dx, (n - 1 - iy) as u32 * s + dy, c);
            }
        }
    }
    out
}

pub fn run(a: PerceiveArgs) -> Result<()> {
    let mut network = match a.segmenter.as_str() {
        "truth" => None,
        "network" => Some(OnnxSegmenter::builtin()?),
        file => Some(OnnxSegmenter::load(std::path::Path::new(file)).context("--segmenter")?),
    };
    let spec = BuildingSpec::resolve(&a.sim)?;
    let (floor, base) = pose(&a.at)?;
    let mut sim = Sim::new(spec);
    if !a.people {
        sim.people.clear();
    }
    let k = sim.world.spec.floor_index(&floor).with_context(|| format!("--at {}: no floor `{floor}`", a.at))?;
    let mut open_door = None;
    if let Some(name) = &a.car_open {
        let car = sim
            .world
            .cars
            .iter()
            .position(|c| &c.name == name)
            .with_context(|| format!("--car-open {name}: no such car"))?;
        if !sim.world.cars[car].floors.contains(&k) {
            bail!("--car-open {name}: the car does not serve floor {floor}");
        }
        sim.elevators.car_call(car, k);
        sim.elevators.cars[car].hold = true;
        // Long enough for a car at the far end of the shaft.
        for _ in 0..1800 {
            if sim.elevators.door_on(car, k) > 0.99 {
                break;
            }
            sim.step(0.1);
        }
        if sim.elevators.door_on(car, k) <= 0.99 {
            bail!("--car-open {name}: the doors did not open on floor {floor} within 180 s");
        }
        open_door = Some(sim.world.cars[car].door(k).center);
    }
    sim.place_robot(&floor, base).with_context(|| format!("--at {}", a.at))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;

    // The drivable region from both lasers.
    let mut returns = Vec::new();
    for m in [LaserModel::front(), LaserModel::rear()] {
        let scan = sim.laser_scan(&m)?;
        returns.extend(m.to_base(&scan));
    }
    let region = drivable_region(&returns, &DrivableOptions::default())?;
    let grid_file = a.out.join("drivable.png");
    grid_png(&region).save(&grid_file).with_context(|| format!("{}", grid_file.display()))?;

    // The LiDAR in the base frame (the robot stands still).
    let lidar = LidarModel::os1_128(1024);
    let points = lidar.to_base(&sim.lidar_scan(&lidar)?);
    let elevator_nodes = sim.graph.elevator_positions(storey_map::FloorId(k as u16));
    let to_building = |p: [f64; 3]| {
        let (s, c) = base[2].sin_cos();
        [base[0] + c * p[0] - s * p[1], base[1] + s * p[0] + c * p[1]]
    };
    // The car the robot waits for (the one brought here): its node, the elevator node
    // nearest its door.
    let target = open_door.and_then(|d| {
        elevator_nodes
            .iter()
            .copied()
            .min_by(|p, q| (p[0] - d[0]).hypot(p[1] - d[1]).total_cmp(&(q[0] - d[0]).hypot(q[1] - d[1])))
    });
    let map = MapContext { base_in_map: base, elevator_nodes, mirror_radius_m: 2.0, target };
    let dock = sim.world.spec.dock.clone().filter(|d| sim.world.spec.floor_index(&d.floor) == Some(k));
    let mut detector = TagDetector::new(TagOptions::default())?;
    let (mut markers, mut elevator, mut images) = (Vec::new(), None, Vec::new());
    let mut best_door_pixels = 0;
    for model in CameraModel::robot_set() {
        let mut img = sim.camera_image(&model)?;
        if let Some(net) = network.as_mut() {
            img.labels = net.segment(&GrayImage::new(img.width, img.height, &img.pixels)?)?;
        }
        let file = a.out.join(format!("camera-{}.png", model.name));
        overlay(&img).save(&file).with_context(|| format!("{}", file.display()))?;
        images.push(file.display().to_string());
        let det = detect_elevator(&points, &img.labels, &model.fov_camera(), &FusionOptions::default(), &map)?;
        let door_pixels =
            det.p_elev.as_ref().map_or(0, |l| l.pixels) + det.p_reflected_robot.as_ref().map_or(0, |l| l.pixels);
        if door_pixels > best_door_pixels {
            best_door_pixels = door_pixels;
            elevator = Some(json!({
                "camera": model.name,
                "p_elev": det.p_elev.as_ref().map(|l| to_building(l.centre)),
                "p_reflected_robot": det.p_reflected_robot.as_ref().map(|l| to_building(l.centre)),
                "accepted": det.accepted,
                "boarding_goal": det.p_elev.as_ref().or(det.p_reflected_robot.as_ref())
                    .and_then(|l| region.nearest([l.centre[0], l.centre[1]])).map(|g| to_building([g[0], g[1], 0.0])),
            }));
        }
        let k_cam = model.intrinsics();
        for t in detector.detect(&GrayImage::new(img.width, img.height, &img.pixels)?) {
            let size = dock.as_ref().and_then(|d| {
                [&d.marker_outside, &d.marker_inside].into_iter().find(|m| m.id == t.id).map(|m| m.size_m)
            });
            let pose = size.map(|s| tag_pose(&t, &k_cam, s)).transpose()?;
            markers.push(json!({
                "camera": model.name,
                "id": t.id,
                "hamming": t.hamming,
                "distance_m": pose.map(|p| p.distance_m()),
                "angle_deg": pose.map(|p| p.bearing_deg()),
                "yaw_deg": pose.map(|p| p.yaw_deg()),
            }));
        }
    }
    let door_centre = sim
        .world
        .cars
        .iter()
        .filter(|c| c.floors.contains(&k))
        .map(|c| c.door(k).center)
        .min_by(|p, q| (p[0] - base[0]).hypot(p[1] - base[1]).total_cmp(&(q[0] - base[0]).hypot(q[1] - base[1])));
    let out = json!({
        "floor": floor,
        "pose": [base[0], base[1], base[2].to_degrees()],
        "segmenter": a.segmenter,
        "drivable": {"r_max_m": region.r_max_m, "boarded": region.boarded(), "cells": region.area_cells()},
        "elevator": elevator,
        "truth": {"door_centre": door_centre},
        "markers": markers,
        "images": images,
        "grid": grid_file.display().to_string(),
    });
    if a.json {
        outln!("{out}");
        return Ok(());
    }
    outln!(
        "drivable region: {} cells, r_max {:.2} m, boarded {}",
        region.area_cells(),
        region.r_max_m,
        region.boarded()
    );
    match &out["elevator"] {
        serde_json::Value::Null => outln!("elevator: none seen"),
        e => outln!(
            "elevator ({} camera): P_elev {}, P_reflected_robot {}, accepted {}; true door centre {}",
            e["camera"].as_str().unwrap_or("?"),
            e["p_elev"],
            e["p_reflected_robot"],
            e["accepted"],
            out["truth"]["door_centre"]
        ),
    }
    for m in &markers {
        outln!(
            "marker {} ({} camera): distance {} m, angle {}°",
            m["id"],
            m["camera"].as_str().unwrap_or("?"),
            m["distance_m"],
            m["angle_deg"]
        );
    }
    outln!("images in {}", a.out.display());
    Ok(())
}

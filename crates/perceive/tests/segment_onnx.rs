//! storey's own segmentation network (`models/elevator-seg.onnx`, run by the pure-Rust
//! [`OnnxSegmenter`]) on simulator views it was not trained on: its labels against the
//! simulator's true masks, and the elevator's position from them (eq. 9-10).

mod common;

use storey_perceive::apriltag::GrayImage;
use storey_perceive::elevator::{FusionOptions, LABEL_ELEVATOR_DOOR, LABEL_ROBOT, detect_elevator};
use storey_perceive::{OnnxSegmenter, Segmenter};
use storey_sim::CameraModel;

/// The training views come from seeds `s · 1 000 003 + 100 k` (`examples/segmentation_dataset.rs`,
/// s = 1); this one is none of them.
const HELD_OUT_SEED: u64 = 0x5EED_7E57_0000;

#[test]
fn the_shipped_network_segments_views_it_never_saw() {
    let mut net = OnnxSegmenter::builtin().unwrap();
    let views = common::views::views(HELD_OUT_SEED, 48);
    let mut inter = [0usize; 3];
    let mut union = [0usize; 3];
    for v in &views {
        let got = net.segment(&GrayImage::new(v.width, v.height, &v.pixels).unwrap()).unwrap();
        assert_eq!(got.len(), v.labels.len());
        for (&g, &t) in got.iter().zip(&v.labels) {
            for l in [LABEL_ELEVATOR_DOOR, LABEL_ROBOT] {
                let (a, b) = (g == l, t == l);
                inter[l as usize] += usize::from(a && b);
                union[l as usize] += usize::from(a || b);
            }
        }
    }
    let iou = |l: u8| inter[l as usize] as f64 / union[l as usize].max(1) as f64;
    let (door, robot) = (iou(LABEL_ELEVATOR_DOOR), iou(LABEL_ROBOT));
    eprintln!("{} held-out views: IoU elevator_door {door:.3}, robot {robot:.3}", views.len());
    // Both classes are in the views (not a vacuous IoU).
    assert!(union[1] > 100_000 && union[2] > 10_000, "{union:?}");
    assert!(door >= 0.8, "IoU elevator_door {door:.3}");
    assert!(robot >= 0.6, "IoU robot {robot:.3}");
}

#[test]
fn the_networks_masks_place_the_door_as_the_true_masks_do() {
    let cam = CameraModel::front().fov_camera();
    let mut net = OnnxSegmenter::builtin().unwrap();
    // As the true masks' test: 1-5 m in front of car A1's door at 0 and ±45°.
    let (door, views) = common::door_views(&[1.0, 2.0, 3.0, 4.0, 5.0], &[-45.0, 0.0, 45.0]);
    assert!(views.len() >= 12, "{} views", views.len());
    let mut worst = 0f64;
    for v in &views {
        let img = &v.image;
        let mask = net.segment(&GrayImage::new(img.width, img.height, &img.pixels).unwrap()).unwrap();
        let det = detect_elevator(&v.points, &mask, &cam, &FusionOptions::default(), &v.map).unwrap();
        let e = det.p_elev.unwrap_or_else(|| panic!("no door from {} m at {}°", v.dist, v.angle_deg));
        let got = common::to_building(v.map.base_in_map, e.centre);
        let err = (got[0] - door.center[0]).hypot(got[1] - door.center[1]);
        eprintln!(
            "{} m, {}°: P_elev {err:.3} m from the door's centre, accepted {}",
            v.dist, v.angle_deg, det.accepted
        );
        worst = worst.max(err);
    }
    // The bound of the true masks' test (perceive/tests/elevator.rs).
    assert!(worst < 0.15, "worst P_elev error {worst:.3} m");
}

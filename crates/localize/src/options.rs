//! The localizer's settings, with the defaults measured in the simulator and on the real
//! scans (the paper gives none of these numbers).

/// Scan-to-map method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapMethod {
    /// Voxelised GICP (the paper's FAST-GICP).
    Vgicp,
    /// GICP with a KD-tree.
    Gicp,
}

/// Localizer settings (a `[localizer]` table of a robot's TOML file names only what it
/// changes; the rest keep these defaults).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerOptions {
    /// Scan voxel for scan-to-map registration (m).
    pub scan_voxel_m: f32,
    /// Scan voxel for NDT odometry (m).
    pub odometry_voxel_m: f32,
    /// Most scan points kept for scan-to-map registration: beyond it the voxel grows.
    pub max_scan_points: usize,
    /// Most scan points kept for odometry.
    pub max_odometry_points: usize,
    /// Points nearer than this to the sensor are dropped (the robot's own body) (m).
    pub min_range_m: f32,
    /// Points farther than this are dropped (m).
    pub max_range_m: f32,
    /// Sliding-window radius `r` around the robot (m). The paper gives no value; 25 m
    /// covers an office corridor's useful structure at a fraction of the floor.
    pub window_radius_m: f64,
    /// The window is rebuilt when the robot is this far from its centre (m).
    pub window_rebuild_m: f64,
    /// Voxel of the map points taken into the window (m).
    pub window_voxel_m: f32,
    /// Scan-to-map method.
    pub method: MapMethod,
    /// VGICP voxel (m) / GICP correspondence distance (m).
    pub resolution_m: f64,
    /// NDT odometry grid (m).
    pub odometry_resolution_m: f64,
    /// Accept: overlap (share of scan points within `resolution_m` of the map) at least
    /// this, or ...
    pub min_overlap: f64,
    /// ... at least this when the correction from the prediction is within `weak_jump_m`
    /// and `weak_jump_rad`.
    pub min_weak_overlap: f64,
    /// See `min_weak_overlap` (m).
    pub weak_jump_m: f64,
    /// See `min_weak_overlap` (rad).
    pub weak_jump_rad: f64,
    /// A weak match (overlap below `min_overlap`) is believed only if its overlap is at
    /// most this below the last accepted one: a crowd or an opened door lowers the overlap
    /// over several scans, a kidnapping (or a wrong floor) in one. After a floor change or
    /// an initialisation the first match has no such reference.
    pub max_overlap_drop: f64,
    /// Accept: RMS distance (m) of the overlapping scan points to the map at most.
    pub max_rmse_m: f64,
    /// Accept: the correction from the prediction at most (m).
    pub max_jump_m: f64,
    /// Accept: ... and at most (rad).
    pub max_jump_rad: f64,
    /// Confidence is high when accepted with at least this overlap.
    pub high_overlap: f64,
    /// Consecutive rejections that make the localizer lost.
    pub lost_after: usize,
    /// Re-initialisation search radius around the last good pose (m).
    pub recover_radius_m: f64,
    /// Fastest the base can move (m/s): faster odometry steps are not believed.
    pub max_speed_mps: f64,
    /// Fastest it can turn (rad/s).
    pub max_turn_rps: f64,
}

impl Default for LocalizerOptions {
    fn default() -> Self {
        LocalizerOptions {
            scan_voxel_m: 0.25,
            odometry_voxel_m: 0.5,
            max_scan_points: 12_000,
            max_odometry_points: 5_000,
            min_range_m: 0.5,
            max_range_m: 60.0,
            window_radius_m: 25.0,
            window_rebuild_m: 3.0,
            window_voxel_m: 0.15,
            method: MapMethod::Vgicp,
            resolution_m: 0.5,
            odometry_resolution_m: 1.0,
            min_overlap: 0.8,
            min_weak_overlap: 0.55,
            weak_jump_m: 0.15,
            weak_jump_rad: 2f64.to_radians(),
            max_overlap_drop: 0.15,
            max_rmse_m: 0.2,
            max_jump_m: 0.5,
            max_jump_rad: 8f64.to_radians(),
            high_overlap: 0.9,
            lost_after: 10,
            recover_radius_m: 5.0,
            max_speed_mps: 3.0,
            max_turn_rps: 2.5,
        }
    }
}

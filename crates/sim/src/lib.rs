//! storey-sim: the building simulator every other module is tested against.
//!
//! A [`BuildingSpec`] (TOML, `docs/building-spec.md`; built-ins [`BUILDING_B`] and
//! [`BUILDING_A`]) compiles into a [`World`] of walls, boxes, stairwells, elevator shafts
//! with mirror car walls and a docking station. A [`Sim`] runs it: elevator cars with the
//! spec's kinematics ([`Elevators`]), people walking and riding ([`Person`]), and the robot
//! ([`Robot`], a differential-drive base that counts its collisions). Sensors are cast on
//! the moment's state: a spinning 3D LiDAR ([`LidarModel`], Ouster presets, mirror
//! reflections and scatter), planar lasers ([`LaserModel`]), cameras ([`CameraModel`]:
//! grayscale images with mirrors, the docking markers and label masks), wheel odometry
//! and a gyro.
//! [`survey`] writes per-floor maps in their own frames with the graph, as independent
//! SLAM runs and a person in JOSM would, and the true transforms.

mod bank;
pub use bank::SharedSim;
mod camera;
pub use camera::{
    BUILDING_LUX, CameraImage, CameraModel, DOOR_HEIGHT_M, Label, MaskErrors, ROBOT_BODY_M, SimSegmenter,
};
mod elevator;
mod error;
mod graph;
mod raycast;
pub mod rng;
mod sensors;
mod sim;
mod spec;
mod survey;
mod world;

pub use elevator::{CarState, DoorPhase, Elevators};
pub use error::{Error, Result};
pub use graph::{DOOR_STANDOFF_M, building_graph};
pub use raycast::{Cylinder, Hit, Scene, Surface};
pub use sensors::{
    ImuModel, ImuSample, LaserModel, LaserScan, LidarModel, LidarScan, OdometryModel, OdometrySample, cast_laser,
    cast_lidar,
};
pub use sim::{Activity, BaseLimits, Contact, Person, ROBOT_RIDERS, Robot, STEP_S, Sim};
pub use spec::{
    BUILDING_A, BUILDING_B, BankSpec, BoxSpec, BuildingSpec, CarDoorSpec, CarSpec, DockSpec, FloorSpec, FloorWallSpec,
    LayoutSpec, MAX_SPEC_BYTES, MarkerSpec, PeopleSpec, RoomSpec, Side, StairSpec, WalkSpec, WallSpec,
};
pub use survey::{SurveyOptions, SurveyReport, survey};
pub use world::{Aabb, Bank, CELL_M, Car, CarDoor, Dock, FloorGeom, Grid, KICK_PLATE_M, Room, Segment, World};

//! Any bytes as a ROS 2 bag file (the first byte picks `.mcap` or `.db3`): open it, list
//! its topics, read every topic's messages and decode the ones storey reads: errors or
//! values, never a panic, a hang or a huge allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_record::bag::Bag;
use storey_record::cdr;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else { return };
    let ext = if pick % 2 == 0 { "mcap" } else { "db3" };
    let path = std::env::temp_dir().join(format!("storey-fuzz-bag-{}.{ext}", std::process::id()));
    if std::fs::write(&path, bytes).is_err() {
        return;
    }
    if let Ok(bag) = Bag::open(&path) {
        for t in bag.topics().to_vec() {
            let Ok(msgs) = bag.messages(&t.name, &t.type_name) else { continue };
            for m in msgs.iter().take(64) {
                match t.type_name.as_str() {
                    "sensor_msgs/msg/PointCloud2" => drop(cdr::point_cloud2(&m.data)),
                    "sensor_msgs/msg/Imu" => drop(cdr::imu(&m.data)),
                    "nav_msgs/msg/Odometry" => drop(cdr::odometry(&m.data)),
                    _ => {}
                }
            }
        }
    }
    let _ = std::fs::remove_file(&path);
});

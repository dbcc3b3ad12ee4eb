//! Any bytes into the ROS 2 CDR decoders (the first byte picks PointCloud2, Imu or
//! Odometry): an error naming the field or a message, never a panic, a hang or an
//! allocation the message's bytes cannot back.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, msg)) = data.split_first() else { return };
    match pick % 3 {
        0 => {
            if let Ok(pc) = storey_record::cdr::point_cloud2(msg) {
                // n points need n · point_step bytes: never more points than bytes.
                assert!(pc.cloud.len() <= msg.len());
            }
        }
        1 => {
            let _ = storey_record::cdr::imu(msg);
        }
        _ => {
            let _ = storey_record::cdr::odometry(msg);
        }
    }
});

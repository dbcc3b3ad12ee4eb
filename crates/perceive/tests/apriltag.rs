//! AprilTag tag36h11 detection on the real photos of the reference library's test
//! (`../shared/data/apriltag/apriltag_test`, ground truth from the reference C detector)
//! and on the family's clean bitmaps.

use storey_perceive::apriltag::{
    GrayImage, Intrinsics, TagDetection, TagDetector, TagOptions, decode_gray, luma_601, render_tag, tag_pose,
};

/// The photo's luma as the reference test reads it (JPEG's Y: ITU-R 601 weights), through
/// the reader `storey tags` uses.
fn load_gray(path: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    decode_gray(&bytes, &path.display().to_string()).unwrap_or_else(|e| panic!("{e}"))
}

/// `id, (x0 y0), (x1 y1), (x2 y2), (x3 y3)` lines.
fn ground_truth(path: &std::path::Path) -> Vec<(u32, [[f64; 2]; 4])> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let clean: String = l.chars().map(|c| if "(),".contains(c) { ' ' } else { c }).collect();
            let v: Vec<f64> = clean.split_whitespace().map(|t| t.parse().unwrap()).collect();
            assert_eq!(v.len(), 9, "{}: {l}", path.display());
            (v[0] as u32, [[v[1], v[2]], [v[3], v[4]], [v[5], v[6]], [v[7], v[8]]])
        })
        .collect()
}

fn centre(c: &[[f64; 2]; 4]) -> [f64; 2] {
    [c.iter().map(|p| p[0]).sum::<f64>() / 4.0, c.iter().map(|p| p[1]).sum::<f64>() / 4.0]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The real photos of `apriltag/apriltag_test` (JPEGs, in name order), if present.
fn photos() -> Option<Vec<std::path::PathBuf>> {
    let dir = storey_testdata::dir("apriltag/apriltag_test")?;
    let mut photos: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    photos.sort();
    Some(photos)
}

#[test]
fn real_photos_match_the_reference_detections() {
    let Some(photos) = photos() else { return };
    assert_eq!(photos.len(), 3);
    // The ground truth was made without edge refinement (the upstream test's settings).
    // The reference C library (pyapriltags 3.4.3) finds 46 of the 47 with these settings.
    let (found, false_pos, worst, _) =
        check_photos(&photos, TagOptions { refine_edges: false, ..TagOptions::default() });
    assert!(found >= 46, "found {found} of 47");
    assert_eq!(false_pos, 0);
    assert!(worst < 0.5, "worst corner {worst} px");
    // With it (the default) the corners move onto the gradients, off the unrefined ground
    // truth: the reference then finds 45, 0.37 px from it on average (3.4 px at worst, a
    // blurred tag whose edge moves).
    let (found, false_pos, _, mean) = check_photos(&photos, TagOptions::default());
    assert!(found >= 45, "found {found} of 47 with edge refinement");
    assert_eq!(false_pos, 0);
    assert!(mean < 0.5, "mean corner {mean} px with edge refinement");
}

/// Searching only the rows below the middle of each real photo finds the tags the whole
/// search finds there, with the same corners (edges refined and bits decoded on the whole
/// image), and none above; at 1 and 2 decimation.
#[test]
fn a_band_of_rows_finds_the_tags_in_it_as_the_whole_search_does() {
    let Some(photos) = photos() else { return };
    let mut compared = 0;
    for decimate in [1, 2] {
        let mut det = TagDetector::new(TagOptions { quad_decimate: decimate, ..TagOptions::default() }).unwrap();
        for photo in &photos {
            let (w, h, px) = load_gray(photo);
            let im = GrayImage::new(w, h, &px).unwrap();
            let first = h / 2;
            let all = det.detect(&im);
            let band = det.detect_below(&im, first);
            let top =
                |t: &storey_perceive::apriltag::TagDetection| t.corners.iter().map(|c| c[1]).fold(f64::MAX, f64::min);
            // The band starts on the threshold's tile grid, at or above `first`.
            let inside: Vec<_> = all.iter().filter(|t| top(t) >= first as f64 + 2.0).collect();
            for t in &inside {
                let m = band.iter().find(|b| b.id == t.id && dist(b.center, t.center) < 1.0);
                let m = m.unwrap_or_else(|| {
                    panic!("{}: tag {} at {:?} not found in the band", photo.display(), t.id, t.center)
                });
                for (a, b) in m.corners.iter().zip(&t.corners) {
                    assert!(dist(*a, *b) < 0.05, "{}: tag {} corner {a:?} vs {b:?}", photo.display(), t.id);
                }
                compared += 1;
            }
            assert!(
                band.iter().all(|b| top(b) >= (first - first % (4 * decimate)) as f64 - 1.0),
                "a tag above the band"
            );
        }
    }
    eprintln!("{compared} tags below the middle compared");
    assert!(compared >= 20, "only {compared} tags below the middle compared");
}

/// (found, false positives, worst corner px, mean corner px) over the photos.
fn check_photos(photos: &[std::path::PathBuf], options: TagOptions) -> (usize, usize, f64, f64) {
    let mut det = TagDetector::new(options.clone()).unwrap();
    let (mut found, mut total, mut false_pos, mut worst, mut sum) = (0, 0, 0, 0f64, 0f64);
    for photo in photos {
        let (w, h, px) = load_gray(photo);
        let tags = det.detect(&GrayImage::new(w, h, &px).unwrap());
        let gt = ground_truth(&photo.with_extension("txt"));
        total += gt.len();
        let mut used = vec![false; tags.len()];
        for (id, corners) in &gt {
            let side = (0..4).map(|i| dist(corners[i], corners[(i + 1) % 4])).fold(f64::INFINITY, f64::min);
            let hit = tags.iter().enumerate().filter(|(k, t)| !used[*k] && t.id == *id).min_by(|a, b| {
                dist(centre(&a.1.corners), centre(corners)).total_cmp(&dist(centre(&b.1.corners), centre(corners)))
            });
            let Some((k, t)) = hit.filter(|(_, t)| dist(centre(&t.corners), centre(corners)) < side / 2.0) else {
                eprintln!("{}: missed tag {id} at {:?}", photo.display(), centre(corners));
                continue;
            };
            used[k] = true;
            found += 1;
            for (a, b) in t.corners.iter().zip(corners) {
                worst = worst.max(dist(*a, *b));
                sum += dist(*a, *b);
            }
        }
        false_pos += used.iter().filter(|u| !**u).count();
        eprintln!("{}: {} tags, {} in the ground truth", photo.display(), tags.len(), gt.len());
    }
    let mean = sum / (4 * found.max(1)) as f64;
    eprintln!(
        "{options:?}: found {found} of {total}, {false_pos} false, corners worst {worst:.4} px, mean {mean:.4} px"
    );
    assert_eq!(total, 47);
    (found, false_pos, worst, mean)
}

/// Tag `k` of ids 0-9 drawn at 20 px per cell, turned by `k % 4` quarter turns
/// counter-clockwise; its outer border corners, in the detector's order, are known.
#[test]
fn clean_bitmaps_decode_with_exact_corners_in_every_rotation() {
    let cell = 20;
    let side = 10 * cell;
    let (cols, margin) = (5usize, 60usize);
    let w = margin * 2 + cols * side + (cols - 1) * margin;
    let h = margin * 2 + 2 * side + margin;
    let mut page = vec![255u8; w * h];
    let mut truth = Vec::new();
    for k in 0..10u32 {
        let mut tile = vec![255u8; side * side];
        render_tag(k, cell, &mut tile, side, 0, 0).unwrap();
        let turns = k % 4;
        let (x0, y0) = (margin + (k as usize % cols) * (side + margin), margin + (k as usize / cols) * (side + margin));
        for y in 0..side {
            for x in 0..side {
                // Counter-clockwise quarter turns of the tile (as numpy's rot90).
                let (sx, sy) = match turns {
                    0 => (x, y),
                    1 => (side - 1 - y, x),
                    2 => (side - 1 - x, side - 1 - y),
                    _ => (y, side - 1 - x),
                };
                page[(y0 + y) * w + x0 + x] = tile[sy * side + sx];
            }
        }
        let (lo, hi) = ((x0 + cell) as f64, (x0 + 9 * cell) as f64);
        let (top, bottom) = ((y0 + cell) as f64, (y0 + 9 * cell) as f64);
        let upright = [[lo, bottom], [hi, bottom], [hi, top], [lo, top]];
        let mut c = upright;
        c.rotate_left(turns as usize);
        truth.push((k, c));
    }
    if let Some(dir) = storey_testdata::dir("apriltag/tag36h11") {
        // Our bitmaps are the family's images, pixel for pixel.
        for k in 0..10u32 {
            let img = image::open(dir.join(format!("tag36_11_{k:05}.png"))).unwrap().to_rgba8();
            let mut ours = vec![0u8; 100];
            render_tag(k, 1, &mut ours, 10, 0, 0).unwrap();
            for (i, p) in img.pixels().enumerate() {
                let white = p[3] == 0 || p[0] > 127;
                assert_eq!(white, ours[i] == 255, "tag {k} pixel {i}");
            }
        }
    }
    let mut det = TagDetector::new(TagOptions::default()).unwrap();
    let tags: Vec<TagDetection> = det.detect(&GrayImage::new(w, h, &page).unwrap());
    assert_eq!(tags.iter().map(|t| t.id).collect::<Vec<_>>(), (0..10).collect::<Vec<_>>());
    for (t, (k, c)) in tags.iter().zip(&truth) {
        assert_eq!(t.hamming, 0, "tag {k}");
        for (i, (a, b)) in t.corners.iter().zip(c).enumerate() {
            assert!(dist(*a, *b) < 0.05, "tag {k} corner {i}: {a:?} vs {b:?}");
        }
    }
}

/// A tag seen by a pinhole camera from a known pose, drawn by inverse mapping each pixel
/// onto the tag's plane: the pose comes back.
#[test]
fn pose_of_a_projected_tag() {
    let k = Intrinsics { fx: 600.0, fy: 600.0, cx: 320.0, cy: 240.0 };
    let (w, h) = (640usize, 480usize);
    let size = 0.16; // the black border's side (m)
    for &(dist_m, yaw_deg, x_m) in &[(1.0, 0.0, 0.0), (2.0, 30.0, 0.2), (3.0, -40.0, -0.3), (1.5, 15.0, 0.1)] {
        let yaw: f64 = f64::to_radians(yaw_deg);
        let (s, c) = yaw.sin_cos();
        // Tag → camera: a turn about the camera's y axis, then the translation.
        let r = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]];
        let t = [x_m, 0.05, dist_m];
        let bitmap = storey_perceive::apriltag::tag_bitmap(3).unwrap();
        let mut px = vec![200u8; w * h];
        // The ray through a point of the pixel meets the tag plane z_tag = 0; 4 × 4
        // samples per pixel, as a lens and a sensor pixel average.
        let rt = |v: [f64; 3]| [0, 1, 2].map(|i| r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2]);
        let tt = rt(t);
        let shade = |fx: f64, fy: f64| -> f64 {
            let dd = rt([(fx - k.cx) / k.fx, (fy - k.cy) / k.fy, 1.0]);
            let lambda = tt[2] / dd[2];
            if lambda <= 0.0 {
                return 200.0;
            }
            // In the tag frame p = Rᵀ(λd - t); cells of size/8, the white margin at -5..-4.
            let cu = ((lambda * dd[0] - tt[0]) / (size / 8.0) + 5.0).floor();
            let cv = ((lambda * dd[1] - tt[1]) / (size / 8.0) + 5.0).floor();
            if (0.0..10.0).contains(&cu) && (0.0..10.0).contains(&cv) {
                if bitmap[cv as usize][cu as usize] { 230.0 } else { 20.0 }
            } else {
                200.0
            }
        };
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        acc += shade(x as f64 + (sx as f64 + 0.5) / 4.0, y as f64 + (sy as f64 + 0.5) / 4.0);
                    }
                }
                px[y * w + x] = (acc / 16.0).round() as u8;
            }
        }
        let mut det = TagDetector::new(TagOptions::default()).unwrap();
        let tags = det.detect(&GrayImage::new(w, h, &px).unwrap());
        assert_eq!(tags.len(), 1, "at {dist_m} m, {yaw_deg}°");
        // The true corners: tag coordinates (-1, 1), (1, 1), (1, -1), (-1, -1) of the border.
        let truth = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0f64]].map(|[u, v]| {
            let p = [u * size / 2.0, v * size / 2.0, 0.0];
            let q: [f64; 3] = [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i]);
            [k.fx * q[0] / q[2] + k.cx, k.fy * q[1] / q[2] + k.cy]
        });
        let corner_err = (0..4).map(|i| dist(tags[0].corners[i], truth[i])).fold(0.0, f64::max);
        eprintln!("corner error {corner_err:.3} px: {:?} vs {truth:?}", tags[0].corners);
        assert!(corner_err < 0.25, "corner error {corner_err} px");
        let pose = tag_pose(&tags[0], &k, size).unwrap();
        let err_t = (0..3).map(|i| (pose.translation[i] - t[i]).powi(2)).sum::<f64>().sqrt();
        eprintln!(
            "{dist_m} m {yaw_deg}°: t {:?} (err {:.4} m) yaw {:.2}° rms {:.3} px",
            pose.translation,
            err_t,
            pose.yaw_deg(),
            pose.rms_px
        );
        assert!(err_t < 0.02 * dist_m, "translation error {err_t} m");
        assert!((pose.yaw_deg() - yaw_deg).abs() < 2.0, "yaw {} vs {yaw_deg}", pose.yaw_deg());
        assert!((pose.distance_m() - (x_m * x_m + 0.0025 + dist_m * dist_m).sqrt()).abs() < 0.02 * dist_m);
    }
}

/// Noise, blocks, stripes and cut-up photos of any size: detections or none, never a
/// panic, and every detection inside the image with a valid id.
#[test]
fn arbitrary_images_never_panic() {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut det = TagDetector::new(TagOptions::default()).unwrap();
    let mut decimated = TagDetector::new(TagOptions { quad_decimate: 3, ..TagOptions::default() }).unwrap();
    for case in 0..300 {
        let (w, h) = (1 + (next() % 160) as usize, 1 + (next() % 160) as usize);
        let mut px: Vec<u8> = match case % 3 {
            0 => (0..w * h).map(|_| next() as u8).collect(),
            1 => (0..w * h).map(|i| if ((i % w) / 3 + (i / w) / 5) % 2 == 0 { 0 } else { 255 }).collect(),
            _ => vec![255; w * h],
        };
        if w >= 40 && h >= 40 && case % 2 == 0 {
            let cell = 1 + (next() % 4) as usize;
            let side = 10 * cell;
            let (x0, y0) = ((next() as usize) % (w - side + 1), (next() as usize) % (h - side + 1));
            render_tag((next() % 587) as u32, cell, &mut px, w, x0, y0).unwrap();
            // Cut a random block out of it.
            let (bx, by) = ((next() as usize) % w, (next() as usize) % h);
            for y in by..(by + 5).min(h) {
                for x in bx..(bx + 7).min(w) {
                    px[y * w + x] = next() as u8;
                }
            }
        }
        let im = GrayImage::new(w, h, &px).unwrap();
        for d in [&mut det, &mut decimated] {
            for t in d.detect(&im) {
                assert!(t.id < 587);
                assert!(t.corners.iter().all(|c| c[0].is_finite() && c[1].is_finite()), "{t:?}");
            }
        }
    }
    assert!(GrayImage::new(40_000, 1, &vec![0; 40_000]).is_err());
}

/// The CRC-32 of PNG chunks (ISO 3309), for hand-made headers.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A PNG signature and IHDR chunk of a `w` × `h` 8-bit gray image, and no pixels.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend(13u32.to_be_bytes());
    out.extend(&ihdr);
    out.extend(crc32(&ihdr).to_be_bytes());
    // An empty IDAT, so the header is read in full, and IEND.
    for name in [b"IDAT", b"IEND"] {
        out.extend(0u32.to_be_bytes());
        out.extend(name);
        out.extend(crc32(name).to_be_bytes());
    }
    out
}

/// Issue 17 (fuzzing the `storey tags` image path): the reader decodes the real photos as
/// JPEG's luma (a gray image is its own luma), and refuses from the header alone an image
/// too wide, too tall or too large, without allocating it; other bytes, and the photos cut
/// short, are errors naming the file.
#[test]
fn images_are_read_with_bounds_and_bad_ones_are_errors() {
    let Some(photos) = photos() else { return };
    let bytes = std::fs::read(&photos[0]).unwrap();
    let (w, h, gray) = decode_gray(&bytes, "photo.jpg").expect("a real photo");
    let rgb = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert_eq!((w, h), (rgb.width() as usize, rgb.height() as usize));
    assert_eq!(gray, luma_601(rgb.as_raw()), "BT.601 luma");
    // A gray PNG comes back as is.
    let page: Vec<u8> = (0..64 * 48).map(|i| (i * 7 % 256) as u8).collect();
    let mut png = Vec::new();
    image::GrayImage::from_raw(64, 48, page.clone())
        .unwrap()
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    assert_eq!(decode_gray(&png, "page.png").unwrap(), (64, 48, page));
    // Headers asking for too much: refused before any pixel is read.
    for (w, h, says) in [(100_000, 10, "limit"), (10, 100_000, "limit"), (16_000, 16_000, "at most")] {
        let e = decode_gray(&png_header(w, h), "page.png").expect_err("too large").to_string();
        eprintln!("{w} x {h}: {e}");
        assert!(e.contains("page.png") && e.contains(says), "{w} x {h}: {e}");
    }
    let e = decode_gray(b"id,x,y\n1,2,3\n", "tags.csv").expect_err("text").to_string();
    assert!(e.contains("tags.csv") && e.contains("not a PNG or JPEG"), "{e}");
    for cut in [0, 2, 100, 1000, bytes.len() / 2, bytes.len() - 10] {
        if let Err(e) = decode_gray(&bytes[..cut], "photo.jpg") {
            assert!(e.to_string().contains("photo.jpg"), "{e}");
        }
    }
}

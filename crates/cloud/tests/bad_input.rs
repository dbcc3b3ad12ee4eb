//! Malformed files: a clear error naming the place, never a panic or a huge allocation.

use storey_cloud::*;

const HEADER: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

fn pcd(rest: &str, data: &[u8]) -> Vec<u8> {
    let mut v = format!("{HEADER}{rest}").into_bytes();
    v.extend_from_slice(data);
    v
}

fn err(bytes: &[u8]) -> String {
    let e = read_pcd(bytes, "t.pcd").expect_err("must fail");
    e.to_string()
}

fn ply_err(bytes: &[u8]) -> String {
    read_ply(bytes, "t.ply").expect_err("must fail").to_string()
}

#[test]
fn pcd_truncated_binary_names_the_sizes() {
    let m = err(&pcd("WIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n", &[0u8; 30]));
    assert!(m.starts_with("t.pcd: data at byte"), "{m}");
    assert!(m.contains("truncated") && m.contains("36") && m.contains("30"), "{m}");
}

#[test]
fn pcd_header_and_count_mismatches() {
    let m = err(&pcd("WIDTH 3\nHEIGHT 2\nPOINTS 5\nDATA binary\n", &[0u8; 100]));
    assert!(m.contains("line 8") && m.contains("POINTS 5 does not match"), "{m}");
    let m = err(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n0 0 0\n");
    assert!(m.contains("SIZE 2"), "{m}");
    let m = err(&pcd("WIDTH 2\nPOINTS 2\nDATA ascii\n1 2 3\n4 5\n", b""));
    assert!(m.contains("line 10") && m.contains("2 values, expected 3"), "{m}");
    let m = err(&pcd("WIDTH 2\nPOINTS 2\nDATA ascii\n1 2 3\n4 five 6\n", b""));
    assert!(m.contains("line 10") && m.contains("`five`"), "{m}");
    let m = err(&pcd("WIDTH 3\nPOINTS 3\nDATA ascii\n1 2 3\n", b""));
    assert!(m.contains("truncated") && m.contains("1 lines"), "{m}");
}

#[test]
fn pcd_unknown_data_kind_and_types() {
    let m = err(&pcd("WIDTH 1\nPOINTS 1\nDATA binary_lz4\n", &[0; 12]));
    assert!(m.contains("line 8") && m.contains("unknown DATA kind `binary_lz4`"), "{m}");
    let m = err(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 2\nTYPE F F F\nWIDTH 1\nDATA ascii\n0 0 0\n");
    assert!(m.contains("TYPE F SIZE 2 is not a PCL type"), "{m}");
    let m = err(b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nDATA ascii\n0 0\n");
    assert!(m.contains("no `z` field"), "{m}");
    let m = err(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n");
    assert!(m.contains("no DATA line"), "{m}");
    let m = err(&pcd("WIDTH 1\nCOLOR red\nDATA ascii\n", b"0 0 0\n"));
    assert!(m.contains("line 7") && m.contains("unknown header key `COLOR`"), "{m}");
}

#[test]
fn pcd_lzf_lies() {
    // Declared compressed size beyond the file.
    let mut data = 1000u32.to_le_bytes().to_vec();
    data.extend_from_slice(&12u32.to_le_bytes());
    data.extend_from_slice(&[11, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    let m = err(&pcd("WIDTH 1\nPOINTS 1\nDATA binary_compressed\n", &data));
    assert!(m.contains("LZF block declares 1000 bytes, only 13 follow"), "{m}");
    // Uncompressed size that does not match the header.
    let mut data = 13u32.to_le_bytes().to_vec();
    data.extend_from_slice(&24u32.to_le_bytes());
    data.extend_from_slice(&[11, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    let m = err(&pcd("WIDTH 1\nPOINTS 1\nDATA binary_compressed\n", &data));
    assert!(m.contains("uncompressed size 24 does not match 1 points of 12 bytes"), "{m}");
    // A stream that decodes short.
    let mut data = 5u32.to_le_bytes().to_vec();
    data.extend_from_slice(&12u32.to_le_bytes());
    data.extend_from_slice(&[3, 1, 2, 3, 4]);
    let m = err(&pcd("WIDTH 1\nPOINTS 1\nDATA binary_compressed\n", &data));
    assert!(m.contains("LZF: output shorter than declared"), "{m}");
}

#[test]
fn huge_declared_sizes_fail_before_allocating() {
    let big = "WIDTH 100000000000\nHEIGHT 1\nPOINTS 100000000000\n";
    for kind in ["binary", "ascii"] {
        let m = err(&pcd(&format!("{big}DATA {kind}\n"), b"1 2 3\n"));
        assert!(m.contains("truncated"), "{kind}: {m}");
    }
    // Issue 17.2: a huge COUNT on one point: the reader reserved COUNT values per point
    // (400 GB here) before reading a byte. Now an error for the missing values.
    let counted = "VERSION 0.7\nFIELDS x y z f\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 100000000000\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 4\n";
    let m = err(counted.as_bytes());
    assert!(m.contains("t.pcd"), "{m}");
    for kind in ["binary", "binary_compressed"] {
        let m = err(counted.replace("ascii", kind).as_bytes());
        assert!(m.contains("t.pcd"), "{kind}: {m}");
    }
    let mut data = 12u32.to_le_bytes().to_vec();
    data.extend_from_slice(&4_294_967_292u32.to_le_bytes());
    data.extend_from_slice(&[0; 12]);
    let m = err(&pcd("WIDTH 357913941\nPOINTS 357913941\nDATA binary_compressed\n", &data));
    assert!(m.contains("more than 12 LZF bytes can hold"), "{m}");
    let m = ply_err(b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0");
    assert!(m.contains("truncated") && m.contains("1000000000000000 vertices"), "{m}");
    let m = ply_err(b"ply\nformat ascii 1.0\nelement vertex 1000000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n");
    assert!(m.contains("truncated"), "{m}");
}

#[test]
fn ply_errors_name_the_line() {
    let m = ply_err(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n");
    assert!(m.contains("truncated"), "{m}");
    let m = ply_err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 two 3\n");
    assert!(m.contains("line 8") && m.contains("`two`"), "{m}");
    let m = ply_err(b"ply\nformat binary_middle_endian 1.0\nend_header\n");
    assert!(m.contains("line 2") && m.contains("unknown format"), "{m}");
    let m = ply_err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty half x\nend_header\n");
    assert!(m.contains("line 4") && m.contains("unknown type `half`"), "{m}");
    let m = ply_err(b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int idx\nend_header\n3 0 1 2\n");
    assert!(m.contains("no `vertex` element"), "{m}");
    let m = ply_err(b"PLY\n");
    assert!(m.contains("line 1"), "{m}");
}

#[test]
fn ply_skips_faces_before_the_vertices() {
    let bytes = b"ply\nformat ascii 1.0\ncomment faces first\nelement face 2\nproperty list uchar int idx\n\
element vertex 2\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nend_header\n\
3 0 1 2\n4 0 1 2 3\n1.5 2 3 255\n4 5 6 7\n";
    let c = read_ply(bytes, "t.ply").unwrap();
    assert_eq!(c.points(), &[[1.5, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert_eq!(c.field("red").unwrap().data, FieldData::U8(vec![255, 7]));
    let mut le = b"ply\nformat binary_big_endian 1.0\nelement face 1\nproperty list uchar short idx\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    le.extend_from_slice(&[2, 0, 1, 0, 2]);
    for v in [1.0f32, -2.0, 3.5] {
        le.extend_from_slice(&v.to_be_bytes());
    }
    assert_eq!(read_ply(&le, "t.ply").unwrap().points(), &[[1.0, -2.0, 3.5]]);
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = PointCloud::from_points(vec![[1.0, 2.0, 3.0]]).with_field("stamp", FieldData::U64(vec![7])).unwrap();
    let out = dir.path().join("a.ply");
    assert!(write(&out, &cloud, Encoding::Binary).unwrap_err().to_string().contains("64-bit"));
    let missing = dir.path().join("no/such/dir/a.pcd");
    assert!(write(&missing, &cloud, Encoding::Binary).is_err());
    assert!(write(&dir.path().join("a.xyz"), &cloud, Encoding::Binary).is_err());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "no partial or temporary files");
    // Overwriting works and keeps the old content until the rename.
    let ok = dir.path().join("b.pcd");
    write(&ok, &cloud, Encoding::Compressed).unwrap();
    write(&ok, &cloud, Encoding::Ascii).unwrap();
    assert_eq!(read(&ok).unwrap(), cloud);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn every_pcl_type_and_count_round_trips() {
    let n = 3;
    let mut c = PointCloud::from_points(vec![[0.5, -1.0, 2.0], [1.0, 1.0, 1.0], [-3.0, 0.0, 9.5]]);
    c.add_field("i8", 1, FieldData::I8(vec![-1, 0, 1])).unwrap();
    c.add_field("u8", 2, FieldData::U8(vec![0, 1, 2, 3, 4, 255])).unwrap();
    c.add_field("i16", 1, FieldData::I16(vec![-300, 0, 300])).unwrap();
    c.add_field("u16", 1, FieldData::U16(vec![65535, 1, 2])).unwrap();
    c.add_field("i32", 1, FieldData::I32(vec![i32::MIN, 0, i32::MAX])).unwrap();
    c.add_field("u32", 1, FieldData::U32(vec![u32::MAX, 0, 1])).unwrap();
    c.add_field("i64", 1, FieldData::I64(vec![i64::MIN, 0, i64::MAX])).unwrap();
    c.add_field("u64", 3, FieldData::U64((0..3 * n as u64).collect())).unwrap();
    c.add_field("f64", 1, FieldData::F64(vec![f64::NAN, 1e300, -0.1])).unwrap();
    c.set_viewpoint(Viewpoint { translation: [1.0, 2.0, 3.0], rotation_wxyz: [0.0, 1.0, 0.0, 0.0] });
    c.set_shape(3, 1).unwrap();
    for enc in [PcdEncoding::Ascii, PcdEncoding::Binary, PcdEncoding::BinaryCompressed] {
        let back = read_pcd(&write_pcd(&c, enc, "t").unwrap(), "t").unwrap();
        assert_eq!(back.points(), c.points(), "{enc:?}");
        assert_eq!(back.viewpoint(), c.viewpoint(), "{enc:?}");
        for (a, b) in back.fields().iter().zip(c.fields()) {
            assert_eq!((&a.name, a.count, a.data.len()), (&b.name, b.count, b.data.len()), "{enc:?}");
            for i in 0..a.data.len() {
                let (x, y) = (a.data.get_f64(i).unwrap(), b.data.get_f64(i).unwrap());
                assert!(x == y || (x.is_nan() && y.is_nan()), "{enc:?} {} {i}: {x} vs {y}", a.name);
            }
        }
    }
}

/// Issue 48.6: text files are read up to their cap, counted while reading: a file one byte
/// over it and an endless one (`/dev/zero`) are errors, never loaded whole.
#[test]
fn text_files_are_read_up_to_their_cap_only() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.toml");
    std::fs::write(&p, "x".repeat(1000)).unwrap();
    assert_eq!(storey_cloud::read_text(&p, 1000).unwrap().len(), 1000);
    let e = storey_cloud::read_text(&p, 999).unwrap_err();
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
    assert!(e.to_string().contains("more than 999 bytes"), "{e}");
    if std::path::Path::new("/dev/zero").exists() {
        assert!(storey_cloud::read_text(std::path::Path::new("/dev/zero"), 1 << 20).is_err());
    }
}

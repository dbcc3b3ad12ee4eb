//! Loading an integrated navigation map of 8 floors with 200k points per floor (binary
//! PCD, generated into a temporary folder at bench start): the manifest, the OSM graph and
//! every floor's cloud.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_map::{Bundle, Edge, Floor, FloorId, Graph, Node, NodeKind, Projection};

fn bundle(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let floors: Vec<Floor> =
        (0..8).map(|k| Floor { name: format!("{}", k + 1), elevation_m: k as f64 * 3.5 }).collect();
    let mut g = Graph { floors, ..Graph::default() };
    for k in 0..8u16 {
        for i in 0..40 {
            g.nodes.push(Node {
                id: (k as i64) * 1000 + i,
                floor: FloorId(k),
                position: [i as f64 * 2.0, 0.0],
                kind: NodeKind::Ordinary,
                name: None,
            });
            if i > 0 {
                let n = g.nodes.len();
                g.edges.push(Edge { from: n - 2, to: n - 1, bidirectional: true, speed_limit: None });
            }
        }
    }
    let b = Bundle::create(dir.path(), &g, Projection { lat0: 50.0, lon0: 7.0 }, None).expect("bundle");
    let mut manifest = std::fs::read_to_string(dir.path().join(storey_map::MANIFEST)).expect("manifest");
    let mut s = 1u64;
    for f in &b.graph.floors {
        let pts: Vec<[f32; 3]> = (0..200_000)
            .map(|_| {
                let mut r = || {
                    s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (s >> 40) as f32 / (1u64 << 24) as f32 * 80.0
                };
                [r(), r() * 0.5, r() * 0.04]
            })
            .collect();
        let file = format!("floor_{}.pcd", f.name);
        storey_cloud::write(
            &dir.path().join(&file),
            &storey_cloud::PointCloud::from_points(pts),
            storey_cloud::Encoding::Binary,
        )
        .expect("cloud");
        manifest = manifest.replacen(
            &format!("name = \"{}\"", f.name),
            &format!("name = \"{}\"\ncloud = \"{file}\"", f.name),
            1,
        );
    }
    std::fs::write(dir.path().join(storey_map::MANIFEST), manifest).expect("manifest");
    c.bench_function("load_bundle_8_floors_200k_points", |bch| {
        bch.iter(|| {
            let b = Bundle::load(dir.path()).expect("load");
            let n: usize =
                b.graph.floors.iter().map(|f| b.floor_cloud(&f.name).expect("cloud").map_or(0, |c| c.len())).sum();
            assert_eq!(n, 1_600_000);
            n
        })
    });
}

criterion_group!(benches, bundle);
criterion_main!(benches);

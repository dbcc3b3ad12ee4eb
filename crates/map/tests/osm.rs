//! OSM XML on the real JOSM-drawn and extracted files of `shared/data/buildings/osm`:
//! counts from the README, and read -> write -> read identical (ids, attributes, unknown
//! tags, relations).

use storey_map::*;

#[test]
fn real_osm_files_read_with_their_counts_and_round_trip() {
    let Some(dir) = storey_testdata::dir("buildings/osm") else { return };
    for (file, nodes, ways, relations) in [
        ("ropod_brsu.osm", 3250, 1202, 278),
        ("kosmindoormap_cologne-central.osm", 1137, 145, 109),
        ("kosmindoormap_paris-gare-de-lyon.osm", 1082, 167, 54),
    ] {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let doc = read_osm(&text, file).unwrap();
        assert_eq!((doc.nodes.len(), doc.ways.len(), doc.relations.len()), (nodes, ways, relations), "{file}");
        let again = read_osm(&write_osm(&doc), "rewritten").unwrap();
        assert_eq!(again, doc, "{file}: content changed in a round trip");
    }
    let text = std::fs::read_to_string(dir.join("ropod_brsu.osm")).unwrap();
    let doc = read_osm(&text, "ropod").unwrap();
    let elevator = doc.nodes.iter().find(|n| tag(&n.tags, "highway") == Some("elevator")).expect("an elevator node");
    assert_eq!(tag(&elevator.tags, "levels").map(|l| l.trim_end_matches(';')), Some("0;1;2"));
    assert!(doc.ways.iter().filter(|w| tag(&w.tags, "highway") == Some("local-way")).count() >= 200);
}

#[test]
fn josm_edits_survive() {
    let text = r#"<?xml version='1.0' encoding='UTF-8'?>
<osm version='0.6' upload='false' generator='JOSM'>
  <node id='-101' action='modify' visible='true' lat='50.7' lon='7.1'>
    <tag k='storey:kind' v='destination' />
    <tag k='ref' v='201' />
    <tag k='note' v='a &amp; b &lt;c&gt; "q"' />
  </node>
  <node id='42' version='3' action='delete' lat='50.70001' lon='7.10002' />
  <way id='-5' action='modify'><nd ref='-101' /><nd ref='42' /><tag k='highway' v='corridor' /></way>
  <relation id='7' version='1'><member type='node' ref='42' role='elevator'/><tag k='type' v='level'/></relation>
</osm>"#;
    let doc = read_osm(text, "edit.osm").unwrap();
    assert_eq!(doc.nodes[0].id, -101);
    assert_eq!(tag(&doc.nodes[0].tags, "note"), Some("a & b <c> \"q\""));
    assert_eq!(doc.nodes[1].attrs, vec![("version".to_string(), "3".to_string()), ("action".into(), "delete".into())]);
    assert_eq!(doc.root[1], ("upload".to_string(), "false".to_string()));
    let again = read_osm(&write_osm(&doc), "again").unwrap();
    assert_eq!(again, doc);
}

#[test]
fn broken_xml_names_the_file_and_line() {
    let e = read_osm("<osm>\n  <node id='1' lat='x' lon='2'/>\n</osm>", "bad.osm").unwrap_err().to_string();
    assert!(e.contains("bad.osm") && e.contains("line 2") && e.contains("lat `x`"), "{e}");
    let e = read_osm("<osm>\n<node id='1' lat='1' lon='2'>\n<tag k='a'/>", "cut.osm").unwrap_err().to_string();
    assert!(e.contains("cut.osm"), "{e}");
    let e = read_osm("<osm><way id='q'></way></osm>", "id.osm").unwrap_err().to_string();
    assert!(e.contains("id `q`"), "{e}");
}

//! OpenStreetMap XML (API 0.6, as JOSM reads and writes it), kept round-trip safe: ids
//! (negative for new objects), every attribute (`version`, `action`, `visible`, …), every
//! tag and every relation survive a read and a write in their order.

use crate::error::{Error, Result};
use quick_xml::events::{BytesStart, Event};
use quick_xml::{Reader, XmlVersion};

/// Attributes or tags as ordered key-value pairs.
pub type Pairs = Vec<(String, String)>;

/// An OSM node.
#[derive(Clone, Debug, PartialEq)]
pub struct OsmNode {
    /// Id (negative: not yet uploaded).
    pub id: i64,
    /// Latitude (degrees).
    pub lat: f64,
    /// Longitude (degrees).
    pub lon: f64,
    /// Other attributes (`version`, `action`, `timestamp`, …).
    pub attrs: Pairs,
    /// Tags.
    pub tags: Pairs,
}

/// An OSM way.
#[derive(Clone, Debug, PartialEq)]
pub struct OsmWay {
    /// Id.
    pub id: i64,
    /// Node ids in order.
    pub nodes: Vec<i64>,
    /// Other attributes.
    pub attrs: Pairs,
    /// Tags.
    pub tags: Pairs,
}

/// A relation member.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    /// `node`, `way` or `relation`.
    pub kind: String,
    /// Referenced id.
    pub reference: i64,
    /// Role.
    pub role: String,
}

/// An OSM relation.
#[derive(Clone, Debug, PartialEq)]
pub struct OsmRelation {
    /// Id.
    pub id: i64,
    /// Members in order.
    pub members: Vec<Member>,
    /// Other attributes.
    pub attrs: Pairs,
    /// Tags.
    pub tags: Pairs,
}

/// A whole OSM file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OsmDoc {
    /// Attributes of `<osm>` (`version`, `generator`, `upload`, …).
    pub root: Pairs,
    /// Attributes of `<bounds>`, if present.
    pub bounds: Option<Pairs>,
    /// Nodes in file order.
    pub nodes: Vec<OsmNode>,
    /// Ways in file order.
    pub ways: Vec<OsmWay>,
    /// Relations in file order.
    pub relations: Vec<OsmRelation>,
}

/// The value of tag `key` in `tags`.
pub fn tag<'a>(tags: &'a Pairs, key: &str) -> Option<&'a str> {
    tags.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
}

fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes()[..pos.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

enum Open {
    Node(OsmNode),
    Way(OsmWay),
    Relation(OsmRelation),
    Other,
}

/// Parses OSM XML; `src` names it in errors (with the line).
pub fn read_osm(text: &str, src: &str) -> Result<OsmDoc> {
    let mut reader = Reader::from_str(text);
    let mut doc = OsmDoc::default();
    let mut stack: Vec<Open> = Vec::new();
    // The root <osm> element: (opened, closed). It is not on the stack (its children are
    // read at depth 0), so its end is tracked apart.
    let mut root = (false, false);
    loop {
        let pos = reader.buffer_position() as usize;
        let err = |message: String| Error::Parse {
            file: src.into(),
            message: format!("line {}: {message}", line_of(text, pos)),
        };
        let ev = reader.read_event().map_err(|e| err(e.to_string()))?;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let empty = matches!(ev, Event::Empty(_));
                let attrs = pairs(e).map_err(err)?;
                let get = |k: &str| attrs.iter().find(|(a, _)| a == k).map(|(_, v)| v.clone());
                let id = || -> Result<i64> {
                    let v = get("id").ok_or_else(|| err("element without id".into()))?;
                    v.parse().map_err(|_| err(format!("id `{v}` is not an integer")))
                };
                let rest = |skip: &[&str]| -> Pairs {
                    attrs.iter().filter(|(k, _)| !skip.contains(&k.as_str())).cloned().collect()
                };
                let open = match e.name().as_ref() {
                    "osm" => {
                        if root.0 {
                            return Err(err("a second <osm> element (a file has one root)".into()));
                        }
                        doc.root = attrs.clone();
                        root = (true, empty);
                        None
                    }
                    "bounds" => {
                        doc.bounds = Some(attrs.clone());
                        Some(Open::Other)
                    }
                    "node" => {
                        // Finite and on the globe: NaN or inf would reach every distance.
                        let coord = |k: &str| -> Result<f64> {
                            let v = get(k).ok_or_else(|| err(format!("node without {k}")))?;
                            let x: f64 = v.parse().map_err(|_| err(format!("{k} `{v}` is not a number")))?;
                            let max = if k == "lat" { 90.0 } else { 180.0 };
                            if !(x.is_finite() && x.abs() <= max) {
                                return Err(err(format!("{k} `{v}` is not a finite number in [-{max}, {max}]")));
                            }
                            Ok(x)
                        };
                        Some(Open::Node(OsmNode {
                            id: id()?,
                            lat: coord("lat")?,
                            lon: coord("lon")?,
                            attrs: rest(&["id", "lat", "lon"]),
                            tags: Vec::new(),
                        }))
                    }
                    "way" => {
                        Some(Open::Way(OsmWay { id: id()?, nodes: Vec::new(), attrs: rest(&["id"]), tags: Vec::new() }))
                    }
                    "relation" => Some(Open::Relation(OsmRelation {
                        id: id()?,
                        members: Vec::new(),
                        attrs: rest(&["id"]),
                        tags: Vec::new(),
                    })),
                    "tag" => {
                        let (Some(k), Some(v)) = (get("k"), get("v")) else {
                            return Err(err("tag without k or v".into()));
                        };
                        match stack.last_mut() {
                            Some(Open::Node(n)) => n.tags.push((k, v)),
                            Some(Open::Way(w)) => w.tags.push((k, v)),
                            Some(Open::Relation(r)) => r.tags.push((k, v)),
                            _ => {}
                        }
                        Some(Open::Other)
                    }
                    "nd" => {
                        let r = get("ref")
                            .and_then(|v| v.parse().ok())
                            .ok_or_else(|| err("nd without an integer ref".into()))?;
                        if let Some(Open::Way(w)) = stack.last_mut() {
                            w.nodes.push(r);
                        }
                        Some(Open::Other)
                    }
                    "member" => {
                        let reference = get("ref")
                            .and_then(|v| v.parse().ok())
                            .ok_or_else(|| err("member without an integer ref".into()))?;
                        let m = Member {
                            kind: get("type").unwrap_or_default(),
                            reference,
                            role: get("role").unwrap_or_default(),
                        };
                        if let Some(Open::Relation(r)) = stack.last_mut() {
                            r.members.push(m);
                        }
                        Some(Open::Other)
                    }
                    _ => Some(Open::Other),
                };
                if let Some(o) = open {
                    stack.push(o);
                    if empty {
                        close(&mut stack, &mut doc);
                    }
                }
            }
            Event::End(ref e) if e.name().as_ref() != "osm" => close(&mut stack, &mut doc),
            Event::End(_) => root.1 = true,
            Event::Eof => break,
            _ => {}
        }
    }
    let eof = |message: &str| Error::Parse { file: src.into(), message: message.into() };
    if !stack.is_empty() {
        return Err(eof("unexpected end of file inside an element"));
    }
    match root {
        (false, _) => Err(eof("no <osm> root element")),
        (true, false) => Err(eof("unexpected end of file: the <osm> root element is never closed")),
        (true, true) => Ok(doc),
    }
}

fn pairs(e: &BytesStart) -> Result<Pairs, String> {
    e.attributes()
        .map(|a| {
            let a = a.map_err(|e| e.to_string())?;
            let k = a.key.as_ref().to_owned();
            let v = a.normalized_value(XmlVersion::Implicit1_0).map_err(|e| e.to_string())?.into_owned();
            Ok((k, v))
        })
        .collect()
}

fn close(stack: &mut Vec<Open>, doc: &mut OsmDoc) {
    match stack.pop() {
        Some(Open::Node(n)) => doc.nodes.push(n),
        Some(Open::Way(w)) => doc.ways.push(w),
        Some(Open::Relation(r)) => doc.relations.push(r),
        _ => {}
    }
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            '\n' => o.push_str("&#10;"),
            c => o.push(c),
        }
    }
    o
}

fn attrs_text(p: &Pairs) -> String {
    p.iter().map(|(k, v)| format!(" {}=\"{}\"", esc(k), esc(v))).collect()
}

fn tags_text(out: &mut String, tags: &Pairs) {
    for (k, v) in tags {
        out.push_str(&format!("    <tag k=\"{}\" v=\"{}\"/>\n", esc(k), esc(v)));
    }
}

/// Writes OSM XML that JOSM opens (and [`read_osm`] reads back identical).
pub fn write_osm(doc: &OsmDoc) -> String {
    let mut root = doc.root.clone();
    if !root.iter().any(|(k, _)| k == "version") {
        root.insert(0, ("version".into(), "0.6".into()));
    }
    let mut out = format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<osm{}>\n", attrs_text(&root));
    if let Some(b) = &doc.bounds {
        out.push_str(&format!("  <bounds{}/>\n", attrs_text(b)));
    }
    for n in &doc.nodes {
        let head = format!("  <node id=\"{}\" lat=\"{}\" lon=\"{}\"{}", n.id, n.lat, n.lon, attrs_text(&n.attrs));
        if n.tags.is_empty() {
            out.push_str(&format!("{head}/>\n"));
        } else {
            out.push_str(&format!("{head}>\n"));
            tags_text(&mut out, &n.tags);
            out.push_str("  </node>\n");
        }
    }
    for w in &doc.ways {
        out.push_str(&format!("  <way id=\"{}\"{}>\n", w.id, attrs_text(&w.attrs)));
        for r in &w.nodes {
            out.push_str(&format!("    <nd ref=\"{r}\"/>\n"));
        }
        tags_text(&mut out, &w.tags);
        out.push_str("  </way>\n");
    }
    for r in &doc.relations {
        out.push_str(&format!("  <relation id=\"{}\"{}>\n", r.id, attrs_text(&r.attrs)));
        for m in &r.members {
            out.push_str(&format!(
                "    <member type=\"{}\" ref=\"{}\" role=\"{}\"/>\n",
                esc(&m.kind),
                m.reference,
                esc(&m.role)
            ));
        }
        tags_text(&mut out, &r.tags);
        out.push_str("  </relation>\n");
    }
    out.push_str("</osm>\n");
    out
}

//! Reading and writing clouds by file: format from the content or the extension, and
//! atomic writes (a temporary file in the same folder, then a rename), so a failed or
//! interrupted write never leaves a partial output.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::pcd::{PcdEncoding, read_pcd, write_pcd};
use crate::ply::{PlyEncoding, read_ply, write_ply};
use std::io::Write;
use std::path::Path;

/// A point-cloud file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// PCL's PCD.
    Pcd,
    /// Stanford PLY.
    Ply,
}

impl Format {
    /// The format named by the path's extension (`.pcd`, `.ply`, any case).
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "pcd" => Some(Format::Pcd),
            "ply" => Some(Format::Ply),
            _ => None,
        }
    }

    /// The format whose magic starts `bytes`: `ply` for PLY; a PCD comment, `VERSION`
    /// or `FIELDS` line for PCD.
    pub fn sniff(bytes: &[u8]) -> Option<Format> {
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            Some(Format::Ply)
        } else if bytes.starts_with(b"# .PCD") || bytes.starts_with(b"VERSION") || bytes.starts_with(b"FIELDS") {
            Some(Format::Pcd)
        } else {
            None
        }
    }
}

/// How to encode a file; each format takes the encodings it has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Encoding {
    /// Text (PCD `ascii`, PLY `ascii`).
    Ascii,
    /// Binary (PCD `binary`, PLY `binary_little_endian`).
    #[default]
    Binary,
    /// PLY `binary_big_endian`.
    BinaryBigEndian,
    /// PCD `binary_compressed` (LZF).
    Compressed,
}

/// The largest text file storey reads as a whole (a map graph, a building, a setting):
/// 64 MiB. Each reader passes its own, smaller cap to [`read_text`] where its files are
/// small (specs 16 MiB, robot files 1 MiB, bundle manifests 1 MiB).
pub const MAX_TEXT_BYTES: u64 = 64 << 20;

/// Reads the text file `path` of at most `max_bytes`, counted while reading (a pipe or
/// `/dev/zero` is cut off there too), before any parser sees it; a longer file is an
/// `InvalidData` error saying so, and so is one that is not UTF-8.
pub fn read_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)?.take(max_bytes.saturating_add(1)).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        let message = format!("more than {max_bytes} bytes: too large for this kind of file");
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, message));
    }
    Ok(text)
}

/// Reads a PCD or PLY file (format sniffed from the content, else from the extension).
pub fn read(path: &Path) -> Result<PointCloud> {
    read_detect(path).map(|(cloud, _)| cloud)
}

/// Like [`read`], and says which format the file was.
pub fn read_detect(path: &Path) -> Result<(PointCloud, Format)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let src = path.display().to_string();
    match Format::sniff(&bytes).or_else(|| Format::from_extension(path)) {
        Some(Format::Pcd) => Ok((read_pcd(&bytes, &src)?, Format::Pcd)),
        Some(Format::Ply) => Ok((read_ply(&bytes, &src)?, Format::Ply)),
        None => Err(Error::UnknownFormat { path: path.to_owned() }),
    }
}

/// Encodes `cloud` in `format`; `dst` names the output in errors.
pub fn encode(cloud: &PointCloud, format: Format, encoding: Encoding, dst: &str) -> Result<Vec<u8>> {
    match (format, encoding) {
        (Format::Pcd, Encoding::Ascii) => write_pcd(cloud, PcdEncoding::Ascii, dst),
        (Format::Pcd, Encoding::Binary) => write_pcd(cloud, PcdEncoding::Binary, dst),
        (Format::Pcd, Encoding::Compressed) => write_pcd(cloud, PcdEncoding::BinaryCompressed, dst),
        (Format::Ply, Encoding::Ascii) => write_ply(cloud, PlyEncoding::Ascii, dst),
        (Format::Ply, Encoding::Binary) => write_ply(cloud, PlyEncoding::BinaryLittleEndian, dst),
        (Format::Ply, Encoding::BinaryBigEndian) => write_ply(cloud, PlyEncoding::BinaryBigEndian, dst),
        (Format::Pcd, Encoding::BinaryBigEndian) => {
            Err(Error::unsupported(dst, "PCD binary data is little-endian only"))
        }
        (Format::Ply, Encoding::Compressed) => Err(Error::unsupported(dst, "PLY has no compressed encoding")),
    }
}

/// Writes `cloud` to `path` in the format of its extension, atomically.
pub fn write(path: &Path, cloud: &PointCloud, encoding: Encoding) -> Result<()> {
    let format = Format::from_extension(path).ok_or_else(|| Error::UnknownFormat { path: path.to_owned() })?;
    let bytes = encode(cloud, format, encoding, &path.display().to_string())?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path")))?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

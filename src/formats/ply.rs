//! PLY point clouds (SPEC.md): `binary_little_endian` written with `float x, y, z; uchar red,
//! green, blue; uchar label`; ascii, binary little- and big-endian read. Other elements (faces)
//! and extra vertex properties are skipped; missing colors read as gray, a missing label as 0
//! (and `has_labels = false`). Non-finite coordinates and labels above 11 are refused.

use crate::cloud::PointCloud;
use crate::labels;
use anyhow::{anyhow, bail, Context, Result};
use std::io::Write;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().unwrap();
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => num!(i16, 2),
            Self::U16 => num!(u16, 2),
            Self::I32 => num!(i32, 4),
            Self::U32 => num!(u32, 4),
            Self::F32 => num!(f32, 4),
            Self::F64 => num!(f64, 8),
        }
    }
}

#[derive(Debug)]
enum Property {
    Scalar(String, Scalar),
    /// A list property: (count type, item type); its name is never needed.
    List(Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    body_start: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header> {
    if !bytes.starts_with(b"ply") {
        bail!("not a PLY file (missing 'ply' magic)");
    }
    let end = find(bytes, b"end_header").ok_or_else(|| anyhow!("header has no end_header"))?;
    let mut body_start = end + b"end_header".len();
    // The header ends with the newline after end_header ("\n" or "\r\n").
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let text = std::str::from_utf8(&bytes[..end]).map_err(|_| anyhow!("header is not text"))?;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = || anyhow!("header line {}: cannot parse {line:?}", ln + 1);
        match t.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                encoding = Some(match t.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::BinaryLe,
                    Some("binary_big_endian") => Encoding::BinaryBe,
                    _ => return Err(bad()),
                })
            }
            Some("element") => {
                let (Some(name), Some(count)) = (t.get(1), t.get(2)) else {
                    return Err(bad());
                };
                let count = count.parse().map_err(|_| bad())?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let el = elements.last_mut().ok_or_else(bad)?;
                let p = if t.get(1) == Some(&"list") {
                    let (Some(c), Some(i), Some(_)) = (t.get(2), t.get(3), t.get(4)) else {
                        return Err(bad());
                    };
                    let c = Scalar::parse(c).ok_or_else(bad)?;
                    let i = Scalar::parse(i).ok_or_else(bad)?;
                    Property::List(c, i)
                } else {
                    let (Some(ty), Some(n)) = (t.get(1), t.get(2)) else {
                        return Err(bad());
                    };
                    Property::Scalar(n.to_string(), Scalar::parse(ty).ok_or_else(bad)?)
                };
                el.props.push(p);
            }
            Some(_) => return Err(bad()),
        }
    }
    Ok(Header {
        encoding: encoding.ok_or_else(|| anyhow!("header has no format line"))?,
        elements,
        body_start,
    })
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// A cursor over the body that yields values in file order.
enum Body<'a> {
    Ascii(std::str::SplitAsciiWhitespace<'a>),
    Binary {
        bytes: &'a [u8],
        pos: usize,
        big: bool,
    },
}

impl Body<'_> {
    fn next(&mut self, ty: Scalar) -> Option<f64> {
        match self {
            Body::Ascii(it) => {
                let tok = it.next()?;
                if ty.is_float() {
                    tok.parse::<f64>().ok()
                } else {
                    tok.parse::<i64>().ok().map(|v| v as f64)
                }
            }
            Body::Binary { bytes, pos, big } => {
                let b = bytes.get(*pos..*pos + ty.size())?;
                *pos += ty.size();
                Some(ty.decode(b, *big))
            }
        }
    }
}

/// Read a PLY point cloud; errors name the file.
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    parse(&bytes).with_context(|| path.display().to_string())
}

/// Parse PLY bytes (see the module docs).
pub fn parse(bytes: &[u8]) -> Result<PointCloud> {
    let h = parse_header(bytes)?;
    let body = &bytes[h.body_start..];
    let mut cur = match h.encoding {
        Encoding::Ascii => Body::Ascii(
            std::str::from_utf8(body)
                .map_err(|_| anyhow!("ascii body is not text"))?
                .split_ascii_whitespace(),
        ),
        Encoding::BinaryLe => Body::Binary {
            bytes: body,
            pos: 0,
            big: false,
        },
        Encoding::BinaryBe => Body::Binary {
            bytes: body,
            pos: 0,
            big: true,
        },
    };
    // Refuse counts the bytes after the header cannot hold before allocating anything.
    let mut need: u128 = 0;
    for el in &h.elements {
        let record: u128 = el
            .props
            .iter()
            .map(|p| match (h.encoding, p) {
                (Encoding::Ascii, _) => 2,
                (_, Property::Scalar(_, t)) => t.size() as u128,
                (_, Property::List(c, _)) => c.size() as u128,
            })
            .sum();
        need += el.count as u128 * record.max(1);
        if need > body.len() as u128 + 1 {
            bail!(
                "truncated: the header claims {} {} items, which need at least {need} bytes, but only {} bytes follow the header",
                el.count,
                el.name,
                body.len()
            );
        }
        if el.name == "vertex" {
            break;
        }
    }
    let mut cloud = None;
    for el in &h.elements {
        if el.name == "vertex" {
            cloud = Some(read_vertices(el, &mut cur)?);
            break;
        }
        skip_element(el, &mut cur)?;
    }
    cloud.ok_or_else(|| anyhow!("no vertex element"))
}

fn skip_element(el: &Element, cur: &mut Body) -> Result<()> {
    for i in 0..el.count {
        for p in &el.props {
            let ok = match p {
                Property::Scalar(_, t) => cur.next(*t).is_some(),
                Property::List(c, t) => match cur.next(*c) {
                    Some(n) if n >= 0.0 => (0..n as usize).all(|_| cur.next(*t).is_some()),
                    _ => false,
                },
            };
            if !ok {
                bail!("truncated in element {} item {i}", el.name);
            }
        }
    }
    Ok(())
}

fn read_vertices(el: &Element, cur: &mut Body) -> Result<PointCloud> {
    let idx = |n: &str| {
        el.props
            .iter()
            .position(|p| matches!(p, Property::Scalar(name, _) if name == n))
    };
    let (Some(ix), Some(iy), Some(iz)) = (idx("x"), idx("y"), idx("z")) else {
        bail!("vertex element lacks x, y, z properties");
    };
    let rgb = [idx("red"), idx("green"), idx("blue")];
    let has_rgb = rgb.iter().all(|i| i.is_some());
    let il = idx("label");
    // a completion's per-point extras (SPEC.md's completed.ply): both, or neither is kept
    let extras = idx("source").zip(idx("confidence"));
    let types: Vec<Option<Scalar>> = el
        .props
        .iter()
        .map(|p| match p {
            Property::Scalar(_, t) => Some(*t),
            Property::List(..) => None,
        })
        .collect();
    let mut cloud = PointCloud::with_capacity(el.count);
    cloud.has_labels = il.is_some();
    let mut vals = vec![0f64; el.props.len()];
    for i in 0..el.count {
        for (k, p) in el.props.iter().enumerate() {
            let v = match p {
                Property::Scalar(_, t) => cur.next(*t),
                Property::List(c, t) => match cur.next(*c) {
                    Some(n) if n >= 0.0 => (0..n as usize)
                        .try_for_each(|_| cur.next(*t).map(|_| ()))
                        .map(|_| 0.0),
                    _ => None,
                },
            };
            vals[k] = v.ok_or_else(|| {
                anyhow!(
                    "truncated: vertex {i} of {} is incomplete or malformed",
                    el.count
                )
            })?;
        }
        let p = [vals[ix] as f32, vals[iy] as f32, vals[iz] as f32];
        if !p.iter().all(|v| v.is_finite()) {
            bail!("vertex {i} has a non-finite coordinate {p:?}");
        }
        let color = if has_rgb {
            let mut c = [0u8; 3];
            for (ch, k) in rgb.iter().enumerate() {
                let k = k.unwrap();
                let v = vals[k];
                let v = if types[k].is_some_and(|t| t.is_float()) {
                    v * 255.0
                } else {
                    v
                };
                c[ch] = v.round().clamp(0.0, 255.0) as u8;
            }
            c
        } else {
            [128, 128, 128]
        };
        let label = match il {
            Some(k) => {
                let v = vals[k];
                if !(v >= 0.0 && v <= labels::NUM_CLASSES as f64 && v.fract() == 0.0) {
                    bail!("vertex {i} has label {v}, not a class id 0..=11");
                }
                v as u8
            }
            None => 0,
        };
        cloud.push(p, color, label);
        if let Some((is, ic)) = extras {
            let (src, conf) = (vals[is], vals[ic]);
            if !((0.0..=255.0).contains(&src) && src.fract() == 0.0) {
                bail!("vertex {i} has source {src}, not a step number 0..=255");
            }
            if !(conf.is_finite() && (0.0..=1.0).contains(&conf)) {
                bail!("vertex {i} has confidence {conf}, not a probability");
            }
            cloud.source.push(src as u8);
            cloud.confidence.push(conf as f32);
        }
    }
    Ok(cloud)
}

/// Write `cloud` as binary little-endian PLY (SPEC.md layout), atomically.
pub fn write(path: &Path, cloud: &PointCloud) -> Result<()> {
    crate::atomic::write_with(path, |w| write_to(w, cloud))
}

/// Write `cloud` in SPEC.md's binary layout to any writer; a cloud that carries per-point
/// sources and confidences ([`PointCloud::has_sources`]) adds `uchar source` and `float
/// confidence` after the label.
pub fn write_to(w: &mut dyn Write, cloud: &PointCloud) -> Result<()> {
    let extras = cloud.has_sources() && !cloud.is_empty();
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment written by cssc\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property uchar label\n{}end_header\n",
        cloud.len(),
        if extras {
            "property uchar source\nproperty float confidence\n"
        } else {
            ""
        }
    )?;
    let mut buf = Vec::with_capacity(16 * 4096);
    for i in 0..cloud.len() {
        for v in cloud.positions[i] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&cloud.colors[i]);
        buf.push(cloud.labels[i]);
        if extras {
            buf.push(cloud.source[i]);
            buf.extend_from_slice(&cloud.confidence[i].to_le_bytes());
        }
        if buf.len() >= 15 * 4096 {
            w.write_all(&buf)?;
            buf.clear();
        }
    }
    w.write_all(&buf)?;
    Ok(())
}

/// Write `cloud` as ascii PLY (for tests and interchange), atomically.
pub fn write_ascii(path: &Path, cloud: &PointCloud) -> Result<()> {
    crate::atomic::write_with(path, |w| {
        write!(
            w,
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
             property uchar label\nend_header\n",
            cloud.len()
        )?;
        for i in 0..cloud.len() {
            let p = cloud.positions[i];
            let c = cloud.colors[i];
            // `{:?}` prints the shortest text that reads back to the same f32.
            writeln!(
                w,
                "{:?} {:?} {:?} {} {} {} {}",
                p[0], p[1], p[2], c[0], c[1], c[2], cloud.labels[i]
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        let mut c = PointCloud::with_capacity(3);
        c.push([0.1, -2.5, 3.0], [1, 2, 3], 5);
        c.push([1e-7, 4.0, 1e6], [255, 0, 128], 11);
        c.push([0.0, 0.0, 0.0], [9, 9, 9], 0);
        c
    }

    #[test]
    fn binary_and_ascii_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.ply"), dir.path().join("b.ply"));
        write(&a, &sample()).unwrap();
        write_ascii(&b, &sample()).unwrap();
        assert_eq!(read(&a).unwrap(), sample());
        assert_eq!(read(&b).unwrap(), sample());
    }

    #[test]
    fn faces_extra_properties_and_big_endian() {
        let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement face 1\n\
            property list uchar int vertex_indices\nelement vertex 1\nproperty double x\n\
            property double y\nproperty double z\nproperty float nx\nproperty float red\n\
            property float green\nproperty float blue\nend_header\n"
            .to_vec();
        bytes.push(3);
        for i in [0i32, 1, 2] {
            bytes.extend_from_slice(&i.to_be_bytes());
        }
        for v in [1.0f64, 2.0, 3.0] {
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        for v in [0.5f32, 1.0, 0.0, 0.5] {
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        let c = parse(&bytes).unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(c.colors, vec![[255, 0, 128]]);
        assert!(!c.has_labels);
    }

    #[test]
    fn malformed_inputs_are_refused() {
        let good = {
            let mut v = Vec::new();
            write_to(&mut v, &sample()).unwrap();
            v
        };
        let msg = |b: &[u8]| format!("{:#}", parse(b).unwrap_err());
        assert!(msg(&good[..good.len() - 3]).contains("truncated"));
        assert!(msg(b"hello").contains("magic"));
        assert!(
            msg(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
                .contains("x, y, z")
        );
        assert!(msg(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 2\n")
            .contains("non-finite"));
        assert!(msg(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty uchar label\nend_header\n1 2 3 12\n")
            .contains("label"));
        assert!(msg(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3 4 5\n")
            .contains("truncated"));
    }
}

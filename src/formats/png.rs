//! PNG images of SPEC.md: 8-bit sRGB color, 16-bit depth in millimeters (0 = missing), 8-bit
//! label ids, 8-bit hole masks (255 = hole), and a colorized label preview (never read back).

use crate::labels;
use anyhow::{bail, Context, Result};
use image::{DynamicImage, ImageBuffer, Luma, Rgb};
use std::path::Path;

/// An 8-bit RGB image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<[u8; 3]>,
}

/// A depth map in meters, row-major; 0 = missing.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// A label map of ids 0..=11, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

fn open(path: &Path) -> Result<DynamicImage> {
    let what = path.display();
    let reader = image::ImageReader::open(path)
        .with_context(|| format!("{what}: cannot open"))?
        .with_guessed_format()
        .with_context(|| format!("{what}: cannot read"))?;
    if reader.format() != Some(image::ImageFormat::Png) {
        bail!("{what}: not a PNG file");
    }
    // the size from the header, before anything is allocated for the pixels
    let (w, h) = image::ImageReader::open(path)
        .with_context(|| format!("{what}: cannot open"))?
        .with_guessed_format()
        .with_context(|| format!("{what}: cannot read"))?
        .into_dimensions()
        .with_context(|| format!("{what}: corrupt or truncated PNG"))?;
    let max = crate::camera::MAX_IMAGE_SIDE;
    if w > max || h > max {
        bail!("{what}: a {w}x{h} image exceeds the {max}x{max} image limit");
    }
    reader
        .decode()
        .with_context(|| format!("{what}: corrupt or truncated PNG"))
}

fn color_name(img: &DynamicImage) -> String {
    format!("{:?}", img.color())
}

/// Read an 8-bit RGB (or RGBA, alpha dropped) PNG.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    let img = open(path)?;
    match &img {
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => {}
        _ => bail!(
            "{}: expected an 8-bit RGB PNG, found {}",
            path.display(),
            color_name(&img)
        ),
    }
    let rgb = img.to_rgb8();
    Ok(RgbImage {
        width: rgb.width(),
        height: rgb.height(),
        data: rgb.pixels().map(|p| p.0).collect(),
    })
}

/// Read a 16-bit grayscale depth PNG; `units_per_meter` is 1000 for millimeters.
pub fn read_depth(path: &Path, units_per_meter: f32) -> Result<DepthImage> {
    if !(units_per_meter.is_finite() && units_per_meter > 0.0) {
        bail!("depth scale {units_per_meter} must be positive");
    }
    let img = open(path)?;
    let DynamicImage::ImageLuma16(g) = img else {
        bail!(
            "{}: expected a 16-bit grayscale depth PNG, found {}",
            path.display(),
            color_name(&img)
        );
    };
    Ok(DepthImage {
        width: g.width(),
        height: g.height(),
        data: g
            .pixels()
            .map(|p| p.0[0] as f32 / units_per_meter)
            .collect(),
    })
}

/// Read an 8-bit label PNG; values above 11 are refused.
pub fn read_label(path: &Path) -> Result<LabelImage> {
    let img = open(path)?;
    let DynamicImage::ImageLuma8(g) = img else {
        bail!(
            "{}: expected an 8-bit grayscale label PNG, found {}",
            path.display(),
            color_name(&img)
        );
    };
    if let Some((i, p)) = g
        .pixels()
        .enumerate()
        .find(|(_, p)| !labels::is_valid(p.0[0]))
    {
        bail!(
            "{}: label {} at pixel ({}, {}) is not a class id 0..=11",
            path.display(),
            p.0[0],
            i as u32 % g.width(),
            i as u32 / g.width()
        );
    }
    Ok(LabelImage {
        width: g.width(),
        height: g.height(),
        data: g.into_raw(),
    })
}

fn encode(img: DynamicImage) -> Result<Vec<u8>> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)?;
    Ok(buf.into_inner())
}

fn save(path: &Path, img: DynamicImage) -> Result<()> {
    let bytes = encode(img)?;
    crate::atomic::write_with(path, |w| {
        w.write_all(&bytes)?;
        Ok(())
    })
}

fn rgb_image(img: &RgbImage) -> DynamicImage {
    let raw: Vec<u8> = img.data.iter().flatten().copied().collect();
    let b = ImageBuffer::<Rgb<u8>, _>::from_raw(img.width, img.height, raw).expect("sized");
    DynamicImage::ImageRgb8(b)
}

pub fn write_rgb(path: &Path, img: &RgbImage) -> Result<()> {
    save(path, rgb_image(img))
}

/// The PNG file of `img`, in memory (for pages that embed their pictures).
pub fn encode_rgb(img: &RgbImage) -> Result<Vec<u8>> {
    encode(rgb_image(img))
}

/// Write depth in millimeters (rounded; values beyond 65.535 m or non-finite become 0 = missing).
pub fn write_depth(path: &Path, img: &DepthImage) -> Result<()> {
    let raw: Vec<u16> = img.data.iter().map(|&d| depth_to_mm(d)).collect();
    let b = ImageBuffer::<Luma<u16>, _>::from_raw(img.width, img.height, raw).expect("sized");
    save(path, DynamicImage::ImageLuma16(b))
}

/// Millimeter code of a depth in meters (0 = missing).
pub fn depth_to_mm(d: f32) -> u16 {
    let mm = (d as f64 * 1000.0).round();
    if mm.is_finite() && mm > 0.0 && mm <= 65535.0 {
        mm as u16
    } else {
        0
    }
}

pub fn write_gray(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<()> {
    let b = ImageBuffer::<Luma<u8>, _>::from_raw(width, height, data).expect("sized");
    save(path, DynamicImage::ImageLuma8(b))
}

pub fn write_label(path: &Path, img: &LabelImage) -> Result<()> {
    write_gray(path, img.width, img.height, img.data.clone())
}

/// Colorized preview of a label image (SPEC.md: written beside, never read back).
pub fn write_label_preview(path: &Path, img: &LabelImage) -> Result<()> {
    let data = img.data.iter().map(|&l| labels::color(l)).collect();
    write_rgb(
        path,
        &RgbImage {
            width: img.width,
            height: img.height,
            data,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_roundtrip_in_millimeters() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let img = DepthImage {
            width: 3,
            height: 2,
            data: vec![0.0, 1.2344, 2.5, 65.535, 70.0, f32::NAN],
        };
        write_depth(&p, &img).unwrap();
        let back = read_depth(&p, 1000.0).unwrap();
        assert_eq!(back.data, vec![0.0, 1.234, 2.5, 65.535, 0.0, 0.0]);
        // An 8-bit image is not a depth map.
        let q = dir.path().join("l.png");
        write_gray(&q, 2, 2, vec![1, 2, 3, 4]).unwrap();
        let e = format!("{:#}", read_depth(&q, 1000.0).unwrap_err());
        assert!(e.contains("16-bit") && e.contains("l.png"), "{e}");
        // Out-of-range labels are refused.
        write_gray(&q, 2, 2, vec![1, 2, 3, 40]).unwrap();
        assert!(read_label(&q).is_err());
    }

    #[test]
    fn truncated_png_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let img = RgbImage {
            width: 8,
            height: 8,
            data: vec![[1, 2, 3]; 64],
        };
        write_rgb(&p, &img).unwrap();
        assert_eq!(read_rgb(&p).unwrap(), img);
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
        let e = format!("{:#}", read_rgb(&p).unwrap_err());
        assert!(e.contains("c.png"), "{e}");
    }
}

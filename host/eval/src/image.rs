//! Image files of the evaluation data: PNG (any colour type, 1–16 bit) to
//! 8-bit grey or to raw sample values, and PFM (Portable Float Map) to `f32`.
//!
//! Images are row-major, `v` (row) down, `u` (column) right; element
//! `(u, v)` is at `v * width + u`.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

/// An error reading an image file; the message names the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {msg}")]
pub struct ImageError {
    /// The file that could not be read.
    pub path: String,
    /// What is wrong with it.
    pub msg: String,
}

fn err(path: &Path, msg: impl Into<String>) -> ImageError {
    ImageError {
        path: path.display().to_string(),
        msg: msg.into(),
    }
}

/// An 8-bit grey image (intensity 0..255).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GreyImage {
    /// Columns, pixels.
    pub width: usize,
    /// Rows, pixels.
    pub height: usize,
    /// Row-major intensities, `width * height` bytes.
    pub data: Vec<u8>,
}

impl GreyImage {
    /// Row `v` (`width` bytes), or `None` past the bottom.
    pub fn row(&self, v: usize) -> Option<&[u8]> {
        let start = v.checked_mul(self.width)?;
        self.data.get(start..start.checked_add(self.width)?)
    }

    /// The image area-averaged to `w × h` (each output pixel is the mean of
    /// the input area it covers, with exact fractional coverage). Rows stay
    /// rows, so a rectified pair stays rectified (disparities scale by
    /// `w / width`). Used to feed real pairs to the 320×240 board.
    pub fn resample(&self, w: usize, h: usize) -> GreyImage {
        let wx = area_weights(self.width, w);
        let wy = area_weights(self.height, h);
        let mut tmp = vec![0f64; w * self.height];
        for (y, row) in self.data.chunks_exact(self.width.max(1)).enumerate() {
            for (x, (first, ws)) in wx.iter().enumerate() {
                tmp[y * w + x] = ws
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * f64::from(row.get(first + k).copied().unwrap_or(0)))
                    .sum();
            }
        }
        let mut data = vec![0u8; w * h];
        for (y, (first, ws)) in wy.iter().enumerate() {
            for x in 0..w {
                let v: f64 = ws
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * tmp.get((first + k) * w + x).copied().unwrap_or(0.0))
                    .sum();
                data[y * w + x] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        GreyImage {
            width: w,
            height: h,
            data,
        }
    }

    /// The image as a binary PGM (`P5`) file, the format handed to the
    /// OpenCV peer so it sees exactly these grey values.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        out.extend_from_slice(&self.data);
        out
    }

    /// The image as an 8-bit grey PNG file (for the SVG overlays).
    pub fn to_png(&self) -> Result<Vec<u8>, String> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| e.to_string())?;
            w.write_image_data(&self.data).map_err(|e| e.to_string())?;
        }
        Ok(out)
    }
}

/// A decoded PNG: every pixel's channels as `u16` sample values (8-bit
/// samples are 0..255, 16-bit ones 0..65535), after expanding palettes and
/// sub-byte depths. Palette images become RGB (or RGBA with transparency).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Samples {
    /// Columns, pixels.
    pub width: usize,
    /// Rows, pixels.
    pub height: usize,
    /// Channels per pixel: 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA.
    pub channels: usize,
    /// Bits per sample after expansion: 8 or 16.
    pub bits: u8,
    /// Whether the file was a palette (colour type 3) image.
    pub from_palette: bool,
    /// Row-major samples, `width * height * channels`.
    pub data: Vec<u16>,
}

/// Decode a PNG file to samples (see [`Samples`]).
pub fn read_png_samples(path: &Path) -> Result<Samples, ImageError> {
    let file = File::open(path).map_err(|e| err(path, format!("cannot open: {e}")))?;
    decode_png_samples(BufReader::new(file)).map_err(|m| err(path, m))
}

/// Decode PNG bytes to samples; the error says what is wrong.
pub fn decode_png_samples<R: Read>(r: R) -> Result<Samples, String> {
    let mut dec = png::Decoder::new(r);
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| format!("not a readable PNG: {e}"))?;
    let from_palette = reader.info().color_type == png::ColorType::Indexed;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("corrupt PNG data: {e}"))?;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("palette was not expanded".into()),
    };
    let bits = match info.bit_depth {
        png::BitDepth::Eight => 8u8,
        png::BitDepth::Sixteen => 16,
        other => return Err(format!("unexpected bit depth {other:?} after expansion")),
    };
    let (w, h) = (info.width as usize, info.height as usize);
    let row_samples = w * channels;
    let mut data = Vec::with_capacity(row_samples * h);
    for v in 0..h {
        let row = buf
            .get(v * info.line_size..)
            .ok_or_else(|| "short PNG frame".to_string())?;
        if bits == 8 {
            data.extend(row.iter().take(row_samples).map(|&b| u16::from(b)));
        } else {
            data.extend(
                row.chunks_exact(2)
                    .take(row_samples)
                    .map(|p| u16::from_be_bytes([p[0], p[1]])),
            );
        }
    }
    if data.len() != row_samples * h {
        return Err("short PNG frame".into());
    }
    Ok(Samples {
        width: w,
        height: h,
        channels,
        bits,
        from_palette,
        data,
    })
}

impl Samples {
    /// Convert to 8-bit grey: colour by ITU-R BT.601 luma
    /// (`0.299 R + 0.587 G + 0.114 B`, rounded, as OpenCV's `cvtColor`),
    /// alpha dropped, 16-bit samples scaled to 8 bits (`round(s / 257)`).
    pub fn to_grey(&self) -> GreyImage {
        let to8 = |s: u16| -> f64 {
            if self.bits == 16 {
                f64::from(s) / 257.0
            } else {
                f64::from(s)
            }
        };
        let data = self
            .data
            .chunks_exact(self.channels)
            .map(|px| {
                let y = if self.channels >= 3 {
                    0.299 * to8(px[0]) + 0.587 * to8(px[1]) + 0.114 * to8(px[2])
                } else {
                    to8(px[0])
                };
                y.round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GreyImage {
            width: self.width,
            height: self.height,
            data,
        }
    }

    /// One scalar value per pixel for a ground-truth map: the grey sample
    /// (grey images) or, for palette/RGB images whose entries are grey
    /// (`R = G = B`), that common value. Colour that is not grey is an error,
    /// since its meaning as a disparity would be a guess.
    pub fn to_scalar(&self) -> Result<Vec<u16>, String> {
        match self.channels {
            1 | 2 => Ok(self
                .data
                .chunks_exact(self.channels)
                .map(|p| p[0])
                .collect()),
            _ => {
                let mut out = Vec::with_capacity(self.width * self.height);
                for (i, p) in self.data.chunks_exact(self.channels).enumerate() {
                    if p[0] != p[1] || p[1] != p[2] {
                        return Err(format!(
                            "pixel ({}, {}) is colour ({}, {}, {}), not grey: cannot read it as a disparity",
                            i % self.width.max(1),
                            i / self.width.max(1),
                            p[0],
                            p[1],
                            p[2]
                        ));
                    }
                    out.push(p[0]);
                }
                Ok(out)
            }
        }
    }
}

/// Read a PNG as 8-bit grey (see [`Samples::to_grey`]).
pub fn read_grey_png(path: &Path) -> Result<GreyImage, ImageError> {
    Ok(read_png_samples(path)?.to_grey())
}

/// A PFM image's first channel, row-major top row first (the file stores
/// rows bottom to top), as `f32`.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatImage {
    /// Columns, pixels.
    pub width: usize,
    /// Rows, pixels.
    pub height: usize,
    /// Row-major values, top row first.
    pub data: Vec<f32>,
}

/// Read a PFM file (`Pf` grey or `PF` colour, first channel kept).
pub fn read_pfm(path: &Path) -> Result<FloatImage, ImageError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    decode_pfm(&bytes).map_err(|m| err(path, m))
}

/// Decode PFM bytes; the error says what is wrong.
pub fn decode_pfm(bytes: &[u8]) -> Result<FloatImage, String> {
    // Header: three whitespace-separated tokens after the magic, then one
    // whitespace byte, then the raster.
    let mut pos = 0usize;
    let mut token = || -> Result<String, String> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err("truncated PFM header".into());
        }
        let t = String::from_utf8_lossy(&bytes[start..pos]).into_owned();
        Ok(t)
    };
    let magic = token()?;
    let channels = match magic.as_str() {
        "Pf" => 1usize,
        "PF" => 3,
        other => return Err(format!("not a PFM file (magic {other:?}, want Pf or PF)")),
    };
    let width: usize = token()?
        .parse()
        .map_err(|_| "PFM width is not a number".to_string())?;
    let height: usize = token()?
        .parse()
        .map_err(|_| "PFM height is not a number".to_string())?;
    let scale: f64 = token()?
        .parse()
        .map_err(|_| "PFM scale is not a number".to_string())?;
    if width == 0 || height == 0 {
        return Err(format!("PFM size {width}x{height} is empty"));
    }
    if scale == 0.0 || !scale.is_finite() {
        return Err("PFM scale must be a non-zero number".into());
    }
    let little = scale < 0.0;
    let start = pos + 1; // the single whitespace byte after the scale
    let n = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(channels))
        .ok_or("PFM size overflows")?;
    let need = n.checked_mul(4).ok_or("PFM size overflows")?;
    let raster = bytes
        .get(start..)
        .filter(|r| r.len() >= need)
        .ok_or_else(|| {
            format!("PFM raster is short: {width}x{height}x{channels} floats need {need} bytes")
        })?;
    let mut data = vec![0f32; width * height];
    for row_in_file in 0..height {
        let v = height - 1 - row_in_file;
        for u in 0..width {
            let k = ((row_in_file * width + u) * channels) * 4;
            let b = [raster[k], raster[k + 1], raster[k + 2], raster[k + 3]];
            data[v * width + u] = if little {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
        }
    }
    Ok(FloatImage {
        width,
        height,
        data,
    })
}

/// For each of `n_out` output cells, the first input index it covers and the
/// coverage weights of the inputs from there (summing to 1).
fn area_weights(n_in: usize, n_out: usize) -> Vec<(usize, Vec<f64>)> {
    if n_in == 0 || n_out == 0 {
        return Vec::new();
    }
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|o| {
            let (a, b) = (o as f64 * scale, (o + 1) as f64 * scale);
            let first = a.floor() as usize;
            let last = (b.ceil() as usize).min(n_in);
            let w = (first..last)
                .map(|i| (((i + 1) as f64).min(b) - (i as f64).max(a)).max(0.0) / scale)
                .collect();
            (first, w)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Encode a PNG in memory.
    pub(crate) fn png_bytes(
        w: u32,
        h: u32,
        color: png::ColorType,
        depth: png::BitDepth,
        palette: Option<Vec<u8>>,
        data: &[u8],
    ) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(color);
            enc.set_depth(depth);
            if let Some(p) = palette {
                enc.set_palette(p);
            }
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(data).unwrap();
        }
        out
    }

    #[test]
    fn rgb_png_converts_to_bt601_grey() {
        let data = [255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30];
        let b = png_bytes(4, 1, png::ColorType::Rgb, png::BitDepth::Eight, None, &data);
        let g = decode_png_samples(&b[..]).unwrap().to_grey();
        assert_eq!((g.width, g.height), (4, 1));
        // 0.299*255 = 76.2, 0.587*255 = 149.7, 0.114*255 = 29.07,
        // 0.299*10 + 0.587*20 + 0.114*30 = 18.13
        assert_eq!(g.data, vec![76, 150, 29, 18]);
    }

    #[test]
    fn rgba_and_grey_alpha_drop_alpha() {
        let rgba = png_bytes(
            1,
            1,
            png::ColorType::Rgba,
            png::BitDepth::Eight,
            None,
            &[100, 100, 100, 7],
        );
        assert_eq!(
            decode_png_samples(&rgba[..]).unwrap().to_grey().data,
            vec![100]
        );
        let ga = png_bytes(
            2,
            1,
            png::ColorType::GrayscaleAlpha,
            png::BitDepth::Eight,
            None,
            &[33, 0, 44, 255],
        );
        assert_eq!(
            decode_png_samples(&ga[..]).unwrap().to_grey().data,
            vec![33, 44]
        );
    }

    #[test]
    fn sixteen_bit_grey_keeps_values_and_scales_to_8_bit() {
        let vals: [u16; 3] = [0, 1000, 65535];
        let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
        let b = png_bytes(
            3,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            None,
            &bytes,
        );
        let s = decode_png_samples(&b[..]).unwrap();
        assert_eq!(s.bits, 16);
        assert_eq!(s.to_scalar().unwrap(), vals.to_vec());
        assert_eq!(s.to_grey().data, vec![0, 4, 255]);
    }

    #[test]
    fn palette_png_decodes_through_the_palette() {
        // Indices 0..3 map to grey 0, 224, 176, 80: the raw indices are not
        // the values.
        let palette = vec![0, 0, 0, 224, 224, 224, 176, 176, 176, 80, 80, 80];
        let b = png_bytes(
            4,
            1,
            png::ColorType::Indexed,
            png::BitDepth::Eight,
            Some(palette),
            &[0, 1, 2, 3],
        );
        let s = decode_png_samples(&b[..]).unwrap();
        assert!(s.from_palette);
        assert_eq!(s.to_scalar().unwrap(), vec![0, 224, 176, 80]);
        // A palette of colours is refused for ground truth.
        let colour = vec![0, 0, 0, 200, 10, 10];
        let b = png_bytes(
            2,
            1,
            png::ColorType::Indexed,
            png::BitDepth::Eight,
            Some(colour),
            &[0, 1],
        );
        let e = decode_png_samples(&b[..]).unwrap().to_scalar().unwrap_err();
        assert!(e.contains("not grey"), "{e}");
    }

    #[test]
    fn low_bit_depth_grey_expands_to_8_bit() {
        // 4 pixels of 2-bit grey: 0,1,2,3 packed MSB first.
        let b = png_bytes(
            4,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Two,
            None,
            &[0b0001_1011],
        );
        let g = decode_png_samples(&b[..]).unwrap().to_grey();
        assert_eq!(g.data, vec![0, 85, 170, 255]);
    }

    #[test]
    fn grey_image_roundtrips_through_png_and_pgm() {
        let g = GreyImage {
            width: 3,
            height: 2,
            data: vec![1, 2, 3, 4, 5, 6],
        };
        let back = decode_png_samples(&g.to_png().unwrap()[..])
            .unwrap()
            .to_grey();
        assert_eq!(back, g);
        let pgm = g.to_pgm();
        assert!(pgm.starts_with(b"P5\n3 2\n255\n"));
        assert_eq!(&pgm[pgm.len() - 6..], &[1, 2, 3, 4, 5, 6]);
        assert_eq!(g.row(1), Some(&[4u8, 5, 6][..]));
        assert_eq!(g.row(2), None);
    }

    fn pfm(w: usize, h: usize, scale: &str, vals_file_order: &[f32], le: bool) -> Vec<u8> {
        let mut b = format!("Pf\n{w} {h}\n{scale}\n").into_bytes();
        for v in vals_file_order {
            b.extend_from_slice(&if le { v.to_le_bytes() } else { v.to_be_bytes() });
        }
        b
    }

    #[test]
    fn pfm_rows_are_flipped_and_inf_kept() {
        // File order is bottom row first.
        let b = pfm(2, 2, "-1.0", &[3.0, f32::INFINITY, 1.0, 2.5], true);
        let img = decode_pfm(&b).unwrap();
        assert_eq!((img.width, img.height), (2, 2));
        assert_eq!(img.data[0], 1.0);
        assert_eq!(img.data[1], 2.5);
        assert_eq!(img.data[2], 3.0);
        assert!(img.data[3].is_infinite());
        // Big-endian (positive scale).
        let b = pfm(1, 1, "1.0", &[7.25], false);
        assert_eq!(decode_pfm(&b).unwrap().data, vec![7.25]);
    }

    #[test]
    fn bad_pfm_files_say_what_is_wrong() {
        assert!(decode_pfm(b"P6\n1 1\n255\n").unwrap_err().contains("magic"));
        assert!(decode_pfm(b"Pf\n2 x\n-1\n").unwrap_err().contains("height"));
        let short = pfm(2, 2, "-1.0", &[1.0], true);
        assert!(decode_pfm(&short).unwrap_err().contains("short"));
        assert!(decode_pfm(b"Pf\n2").unwrap_err().contains("truncated"));
    }

    #[test]
    fn missing_or_corrupt_files_name_the_file() {
        let e = read_png_samples(Path::new("/nonexistent/left.png")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/left.png"), "{e}");
        let dir = std::env::temp_dir().join(format!("glance-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("garbage.png");
        std::fs::write(&p, b"not a png at all").unwrap();
        let e = read_png_samples(&p).unwrap_err().to_string();
        assert!(e.contains("garbage.png") && e.contains("PNG"), "{e}");
        let p = dir.join("garbage.pfm");
        std::fs::write(&p, b"Pf\n").unwrap();
        let e = read_pfm(&p).unwrap_err().to_string();
        assert!(e.contains("garbage.pfm"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn resample_averages_areas_and_keeps_rows() {
        // 4×2 → 2×1: each output pixel is the mean of a 2×2 block.
        let img = GreyImage {
            width: 4,
            height: 2,
            data: vec![0, 10, 20, 30, 40, 50, 60, 70],
        };
        let r = img.resample(2, 1);
        assert_eq!((r.width, r.height), (2, 1));
        assert_eq!(r.data, vec![25, 45]);
        // Non-integer factor: 3 → 2 columns, constant image stays constant.
        let flat = GreyImage {
            width: 3,
            height: 3,
            data: vec![77; 9],
        };
        assert_eq!(flat.resample(2, 2).data, vec![77; 4]);
        // 6 → 3 columns: a constant stays, a step's middle pixel averages it.
        let step = GreyImage {
            width: 6,
            height: 3,
            data: [10, 10, 10, 200, 200, 200].repeat(3),
        };
        assert_eq!(step.resample(3, 3).data, [10, 105, 200].repeat(3));
    }

    /// The board's 384 → 320 columns: every input sample is covered once
    /// in all, and every output's weights sum to 1.
    #[test]
    fn area_weights_cover_the_input_once() {
        let w = area_weights(384, 320);
        let mut cover = vec![0f64; 384];
        for (first, ws) in &w {
            let scale = 384.0 / 320.0;
            for (k, wk) in ws.iter().enumerate() {
                cover[first + k] += wk * scale;
            }
        }
        assert!(cover.iter().all(|c| (c - 1.0).abs() < 1e-9), "{cover:?}");
        assert!(w
            .iter()
            .all(|(_, ws)| (ws.iter().sum::<f64>() - 1.0).abs() < 1e-9));
    }
}

//! An SVG per scene: the left grey image (embedded as a base64 PNG) with the
//! left segments drawn over it, coloured by how the core fared on them.

use std::fmt::Write as _;

use super::image::GreyImage;
use super::metrics::Outcome;
use super::truth::SegmentLine;

/// Colour of each outcome.
pub fn colour(o: Outcome) -> &'static str {
    match o {
        Outcome::Top1Correct => "#00d000",
        Outcome::Recalled => "#ffb000",
        Outcome::Missed => "#ff0000",
        Outcome::NoTruth => "#3080ff",
    }
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                s.push(A[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// Render the overlay. `segments` are `(line, outcome)` in image pixels.
pub fn render(
    title: &str,
    left: &GreyImage,
    segments: &[(SegmentLine, Outcome)],
) -> Result<String, String> {
    let (w, h) = (left.width, left.height);
    let png = left.to_png()?;
    let stroke = (w.max(h) as f64 / 400.0).clamp(1.0, 4.0);
    let mut s = String::new();
    let legend_h = 22;
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{w}" height="{}" viewBox="0 0 {w} {}">"#,
        h + legend_h,
        h + legend_h
    );
    let _ = writeln!(s, "<title>{}</title>", escape(title));
    let _ = writeln!(
        s,
        r#"<image x="0" y="0" width="{w}" height="{h}" xlink:href="data:image/png;base64,{}"/>"#,
        base64(&png)
    );
    let _ = writeln!(
        s,
        r#"<g stroke-width="{stroke:.1}" stroke-linecap="round">"#
    );
    for (line, o) in segments {
        // Pixel centres: column u, row v sits at (u + 0.5, v + 0.5).
        let (v0, v1) = (f64::from(line.v_top), f64::from(line.v_bot));
        let _ = writeln!(
            s,
            r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="{}"/>"#,
            line.u_at(v0) + 0.5,
            v0 + 0.5,
            line.u_at(v1) + 0.5,
            v1 + 0.5,
            colour(*o)
        );
    }
    s.push_str("</g>\n");
    let y = h + 16;
    let font = (w as f64 / 28.0).clamp(6.0, 13.0);
    let _ = write!(
        s,
        r##"<rect x="0" y="{h}" width="{w}" height="{legend_h}" fill="#ffffff"/><text x="4" y="{y}" font-family="sans-serif" font-size="{font:.1}">"##
    );
    for (o, label) in [
        (Outcome::Top1Correct, "top-1 ok"),
        (Outcome::Recalled, "recalled"),
        (Outcome::Missed, "missed"),
        (Outcome::NoTruth, "no GT"),
    ] {
        let _ = write!(
            s,
            r#"<tspan fill="{}">■ {label}</tspan><tspan>   </tspan>"#,
            colour(o)
        );
    }
    s.push_str("</text>\n</svg>\n");
    Ok(s)
}

fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn overlay_has_image_and_one_line_per_segment() {
        let img = GreyImage {
            width: 8,
            height: 6,
            data: vec![128; 48],
        };
        let seg = SegmentLine {
            v_top: 1,
            v_bot: 4,
            a: 3.0,
            c: 0.0,
            v_mean: 2.5,
        };
        let svg = render(
            "t<1>",
            &img,
            &[(seg, Outcome::Missed), (seg, Outcome::Top1Correct)],
        )
        .unwrap();
        assert!(svg.contains("data:image/png;base64,iVBOR"));
        assert_eq!(svg.matches("<line ").count(), 2);
        assert!(svg.contains(r##"stroke="#ff0000""##));
        assert!(svg.contains("t&lt;1&gt;"));
        assert!(svg.trim_end().ends_with("</svg>"));
    }
}

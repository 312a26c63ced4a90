//! A line chart on a PDF page: a frame, grid lines at round ticks with their labels, both axes
//! labelled, a legend above the frame, lines clipped to the frame. Charts drawn with the same
//! `Frame` x and width share their time axis to the point.

use super::{BLACK, Font, GREY, LIGHT_GREY, Page, Rgb, text_width};

/// The plotting area on the page, points (bottom left corner and size).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub x: f32,
    pub y: f32,
    pub width: f32,
    pub height: f32,
}

/// One named line; a gap in the data (a rest between episodes) splits it into segments.
#[derive(Debug, Clone, PartialEq)]
pub struct ChartLine {
    pub name: String,
    pub colour: Rgb,
    pub dash: bool,
    pub width: f32,
    pub segments: Vec<Vec<(f64, f64)>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<ChartLine>,
    /// Vertical markers (safety stops), x values.
    pub markers: Vec<f64>,
    pub marker_colour: Rgb,
}

const TICK_SIZE: f32 = 7.5;
const LABEL_SIZE: f32 = 8.5;

impl Chart {
    pub fn draw(&self, page: &mut Page, f: Frame) {
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.y_range;
        let px = |x: f64| f.x + ((x - x0) / (x1 - x0)) as f32 * f.width;
        let py = |y: f64| f.y + ((y - y0) / (y1 - y0)) as f32 * f.height;
        for t in ticks(x0, x1, 8) {
            let x = px(t);
            page.line((x, f.y), (x, f.y + f.height), LIGHT_GREY, 0.4);
            page.text_centred(x, f.y - 10.0, TICK_SIZE, &tick_label(t));
        }
        for t in ticks(y0, y1, 5) {
            let y = py(t);
            page.line((f.x, y), (f.x + f.width, y), LIGHT_GREY, 0.4);
            page.text_right(f.x - 3.0, y - 2.5, TICK_SIZE, Font::Regular, &tick_label(t));
        }
        page.rect_outline(f.x, f.y, f.width, f.height, GREY, 0.6);
        page.text_centred(f.x + f.width / 2.0, f.y - 22.0, LABEL_SIZE, &self.x_label);
        page.text_vertical(f.x - 26.0, f.y + f.height / 2.0, LABEL_SIZE, &self.y_label);
        page.clipped(f.x, f.y, f.width, f.height, |page| {
            for &m in &self.markers {
                page.line(
                    (px(m), f.y),
                    (px(m), f.y + f.height),
                    self.marker_colour,
                    0.8,
                );
            }
            for line in &self.lines {
                for segment in &line.segments {
                    let points: Vec<(f32, f32)> =
                        segment.iter().map(|&(x, y)| (px(x), py(y))).collect();
                    page.polyline(&points, line.colour, line.width, line.dash);
                }
            }
        });
        self.legend(page, f);
    }

    /// Swatch and name of each line, right-aligned above the frame.
    fn legend(&self, page: &mut Page, f: Frame) {
        let entry = |l: &ChartLine| 16.0 + text_width(&l.name, TICK_SIZE, Font::Regular) + 10.0;
        let total: f32 = self.lines.iter().map(entry).sum();
        let mut x = f.x + f.width - total;
        let y = f.y + f.height + 4.0;
        for line in &self.lines {
            page.polyline(
                &[(x, y + 2.5), (x + 12.0, y + 2.5)],
                line.colour,
                line.width.max(1.0),
                line.dash,
            );
            page.text(x + 16.0, y, TICK_SIZE, Font::Regular, BLACK, &line.name);
            x += entry(line);
        }
    }
}

/// Round tick values within `from..=to`, about `count` of them (steps of 1, 2 or 5 x 10^k).
pub fn ticks(from: f64, to: f64, count: usize) -> Vec<f64> {
    let span = to - from;
    if span.is_nan() || span <= 0.0 || span.is_infinite() {
        return Vec::new();
    }
    let raw = span / count.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    // The step of 1, 2, 5 or 10 x 10^k whose tick count comes nearest `count`.
    let intervals = |step: f64| (span / step - count as f64).abs();
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .min_by(|a, b| intervals(*a).total_cmp(&intervals(*b)))
        .unwrap_or(magnitude);
    let first = (from / step).ceil() as i64;
    let last = (to / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn tick_label(value: f64) -> String {
    if (value - value.round()).abs() < 1e-9 {
        format!("{value:.0}")
    } else {
        let s = format!("{value:.2}");
        s.trim_end_matches('0').to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_inside_the_range() {
        assert_eq!(
            ticks(0.0, 120.0, 5),
            [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0]
        );
        let unit = ticks(0.0, 1.0, 5);
        assert_eq!(unit.len(), 6);
        assert!(
            unit.iter()
                .zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
        assert_eq!(ticks(3.0, 1000.0, 8)[0], 100.0);
        assert!(ticks(1.0, 1.0, 5).is_empty());
        assert_eq!(tick_label(0.6000000000000001), "0.6");
        assert_eq!(tick_label(40.0), "40");
    }
}

//! A few-page PDF document of text and line drawings, on A4 in points (1/72 in, origin at the
//! bottom left), over `pdf-writer`. Text is set in the standard Helvetica fonts every PDF reader
//! has (nothing embedded), in the Windows ANSI encoding: Latin-1 and a few typographic marks; any
//! other character prints as '?'. `chart` draws line charts on a page.

pub mod chart;

use pdf_writer::types::LineCapStyle;
use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, Str, TextStr};

pub const PAGE_WIDTH: f32 = 595.0;
pub const PAGE_HEIGHT: f32 = 842.0;

pub type Rgb = [f32; 3];
pub const BLACK: Rgb = [0.0, 0.0, 0.0];
pub const GREY: Rgb = [0.45, 0.45, 0.45];
pub const LIGHT_GREY: Rgb = [0.85, 0.85, 0.85];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Font {
    Regular,
    Bold,
}

impl Font {
    fn resource(self) -> Name<'static> {
        match self {
            Font::Regular => Name(b"F1"),
            Font::Bold => Name(b"F2"),
        }
    }
}

/// One page's drawing.
pub struct Page {
    content: Content,
}

impl Default for Page {
    fn default() -> Self {
        Self {
            content: Content::new(),
        }
    }
}

impl Page {
    pub fn text(&mut self, x: f32, y: f32, size: f32, font: Font, colour: Rgb, text: &str) {
        let [r, g, b] = colour;
        self.content
            .set_fill_rgb(r, g, b)
            .begin_text()
            .set_font(font.resource(), size)
            .next_line(x, y)
            .show(Str(&win_ansi(text)))
            .end_text();
    }

    /// `text` ending at `x`.
    pub fn text_right(&mut self, x: f32, y: f32, size: f32, font: Font, text: &str) {
        self.text(x - text_width(text, size, font), y, size, font, BLACK, text);
    }

    /// `text` centred on `x`.
    pub fn text_centred(&mut self, x: f32, y: f32, size: f32, text: &str) {
        let w = text_width(text, size, Font::Regular);
        self.text(x - w / 2.0, y, size, Font::Regular, BLACK, text);
    }

    /// `text` turned a quarter to the left (reading upwards), centred on `y`.
    pub fn text_vertical(&mut self, x: f32, y: f32, size: f32, text: &str) {
        let w = text_width(text, size, Font::Regular);
        self.content
            .set_fill_rgb(0.0, 0.0, 0.0)
            .begin_text()
            .set_font(Font::Regular.resource(), size)
            .set_text_matrix([0.0, 1.0, -1.0, 0.0, x, y - w / 2.0])
            .show(Str(&win_ansi(text)))
            .end_text();
    }

    /// A line through `points`; `dash` draws it dashed.
    pub fn polyline(&mut self, points: &[(f32, f32)], colour: Rgb, width: f32, dash: bool) {
        let Some(&(x0, y0)) = points.first() else {
            return;
        };
        let [r, g, b] = colour;
        let c = &mut self.content;
        c.save_state()
            .set_stroke_rgb(r, g, b)
            .set_line_width(width)
            .set_line_cap(LineCapStyle::RoundCap);
        if dash {
            c.set_dash_pattern([3.0, 2.0], 0.0);
        }
        c.move_to(x0, y0);
        for &(x, y) in &points[1..] {
            c.line_to(x, y);
        }
        c.stroke().restore_state();
    }

    pub fn line(&mut self, from: (f32, f32), to: (f32, f32), colour: Rgb, width: f32) {
        self.polyline(&[from, to], colour, width, false);
    }

    pub fn rect_outline(&mut self, x: f32, y: f32, w: f32, h: f32, colour: Rgb, width: f32) {
        let [r, g, b] = colour;
        self.content
            .save_state()
            .set_stroke_rgb(r, g, b)
            .set_line_width(width)
            .rect(x, y, w, h)
            .stroke()
            .restore_state();
    }

    pub fn rect_fill(&mut self, x: f32, y: f32, w: f32, h: f32, colour: Rgb) {
        let [r, g, b] = colour;
        self.content
            .save_state()
            .set_fill_rgb(r, g, b)
            .rect(x, y, w, h)
            .fill_nonzero()
            .restore_state();
    }

    /// Draws what `draw` draws only inside the rectangle (a plot's lines stay in its frame).
    pub fn clipped(&mut self, x: f32, y: f32, w: f32, h: f32, draw: impl FnOnce(&mut Page)) {
        self.content
            .save_state()
            .rect(x, y, w, h)
            .clip_nonzero()
            .end_path();
        draw(self);
        self.content.restore_state();
    }
}

/// Pages in order, then the file.
pub struct Document {
    title: String,
    pub pages: Vec<Page>,
}

impl Document {
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_owned(),
            pages: Vec::new(),
        }
    }

    /// A new last page.
    pub fn add_page(&mut self) -> &mut Page {
        self.pages.push(Page::default());
        self.pages.last_mut().expect("just pushed")
    }

    /// The PDF file's bytes.
    pub fn finish(self) -> Vec<u8> {
        let mut pdf = Pdf::new();
        let catalog = Ref::new(1);
        let tree = Ref::new(2);
        let info = Ref::new(3);
        let fonts = [(Font::Regular, Ref::new(4)), (Font::Bold, Ref::new(5))];
        let first = 6;
        let page_ref = |i: usize| Ref::new(first + 2 * i as i32);
        let content_ref = |i: usize| Ref::new(first + 2 * i as i32 + 1);

        pdf.catalog(catalog).pages(tree);
        pdf.pages(tree)
            .kids((0..self.pages.len()).map(page_ref))
            .count(self.pages.len() as i32);
        pdf.document_info(info)
            .title(TextStr(&self.title))
            .creator(TextStr(concat!("StimLoop ", env!("CARGO_PKG_VERSION"))));
        for (font, id) in fonts {
            let base = match font {
                Font::Regular => Name(b"Helvetica"),
                Font::Bold => Name(b"Helvetica-Bold"),
            };
            pdf.type1_font(id)
                .base_font(base)
                .encoding_predefined(Name(b"WinAnsiEncoding"));
        }
        for (i, page) in self.pages.into_iter().enumerate() {
            let mut p = pdf.page(page_ref(i));
            p.media_box(Rect::new(0.0, 0.0, PAGE_WIDTH, PAGE_HEIGHT))
                .parent(tree)
                .contents(content_ref(i));
            let mut resources = p.resources();
            let mut dict = resources.fonts();
            for (font, id) in fonts {
                dict.pair(font.resource(), id);
            }
            dict.finish();
            resources.finish();
            p.finish();
            pdf.stream(content_ref(i), &page.content.finish());
        }
        pdf.finish()
    }
}

/// Width of `text` at `size`, from the fonts' metrics (Adobe's AFM files of Helvetica).
pub fn text_width(text: &str, size: f32, font: Font) -> f32 {
    let units: u32 = win_ansi(text).iter().map(|&b| glyph_width(b)).sum();
    // Helvetica-Bold is about 6 % wider on average; exact widths matter only for right alignment,
    // which the report does in the regular face.
    let scale = if font == Font::Bold { 1.06 } else { 1.0 };
    units as f32 * size / 1000.0 * scale
}

/// `text` broken at spaces into lines no wider than `width` (a word longer than that stays whole);
/// its own line breaks are kept.
pub fn wrap(text: &str, size: f32, width: f32) -> Vec<String> {
    let mut lines = Vec::new();
    for paragraph in text.lines() {
        let mut line = String::new();
        for word in paragraph.split(' ') {
            let candidate = if line.is_empty() {
                word.to_owned()
            } else {
                format!("{line} {word}")
            };
            if !line.is_empty() && text_width(&candidate, size, Font::Regular) > width {
                lines.push(std::mem::replace(&mut line, word.to_owned()));
            } else {
                line = candidate;
            }
        }
        lines.push(line);
    }
    lines
}

/// `text` in the Windows ANSI encoding (code page 1252).
fn win_ansi(text: &str) -> Vec<u8> {
    text.chars()
        .map(|c| match c {
            '\u{2013}' => 0x96, // en dash
            '\u{2014}' => 0x97, // em dash
            '\u{2026}' => 0x85, // ellipsis
            '\u{2018}' => 0x91,
            '\u{2019}' => 0x92,
            '\u{201C}' => 0x93,
            '\u{201D}' => 0x94,
            '\u{2022}' => 0x95, // bullet
            '\u{2212}' => b'-', // minus sign
            c if (' '..='~').contains(&c) || ('\u{A0}'..='\u{FF}').contains(&c) => c as u8,
            _ => b'?',
        })
        .collect()
}

/// Helvetica's advance width of a Windows ANSI byte, in 1/1000 of the font size.
fn glyph_width(byte: u8) -> u32 {
    const ASCII: [u16; 95] = [
        278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278,
        278, // ' '..'/'
        556, 556, 556, 556, 556, 556, 556, 556, 556, 556, 278, 278, 584, 584, 584,
        556, // '0'..'?'
        1015, 667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667, 556, 833, 722,
        778, // '@'..'O'
        667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 278, 278, 278, 469,
        556, // 'P'..'_'
        333, 556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833, 556,
        556, // '`'..'o'
        556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500, 334, 260, 334, 584, // 'p'..'~'
    ];
    match byte {
        b' '..=b'~' => u32::from(ASCII[usize::from(byte - b' ')]),
        0x96 | 0x95 => 556,
        0x97 | 0x85 => 1000,
        0xB0 => 400, // degree
        0xB7 => 278, // middle dot
        _ => 556,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_follow_the_font_metrics() {
        // "Hello" in Helvetica: 722 + 556 + 222 + 222 + 556 = 2278 units.
        assert!((text_width("Hello", 10.0, Font::Regular) - 22.78).abs() < 1e-4);
        assert_eq!(win_ansi("70 °C · ok – ✓"), b"70 \xB0C \xB7 ok \x96 ?");
    }

    #[test]
    fn wrapping_keeps_words_and_line_breaks() {
        let lines = wrap("one two three four\nfive", 10.0, 40.0);
        assert_eq!(lines, ["one two", "three", "four", "five"]);
        assert!(
            lines
                .iter()
                .all(|l| text_width(l, 10.0, Font::Regular) <= 40.0)
        );
    }

    #[test]
    fn a_document_is_a_pdf_with_its_pages() {
        let mut doc = Document::new("test");
        doc.add_page()
            .text(72.0, 700.0, 12.0, Font::Bold, BLACK, "first");
        doc.add_page()
            .polyline(&[(0.0, 0.0), (10.0, 10.0)], GREY, 1.0, true);
        let bytes = doc.finish();
        let text = String::from_utf8_lossy(&bytes);
        assert!(bytes.starts_with(b"%PDF-"));
        assert!(text.contains("/Count 2"), "{text}");
        assert!(text.contains("(first) Tj"), "{text}");
    }
}

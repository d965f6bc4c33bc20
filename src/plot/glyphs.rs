//! Text for the PNG figures. plotters 0.3.7 draws ab_glyph text glyph by glyph at the pen
//! position but drops each glyph's left side bearing, so narrow letters drift left and words
//! look broken ("achie ved"). [`GlyphText`] wraps a pixel backend and draws text itself,
//! with the bearings; everything else, text layout included, is left to plotters, so the
//! PNG is laid out exactly like the SVG.

use ab_glyph::{point, Font, FontRef, ScaleFont};
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

/// A backend whose text is drawn from `font`; every other call goes to the inner backend.
pub(crate) struct GlyphText<B> {
    pub inner: B,
    pub font: &'static [u8],
}

impl<B: DrawingBackend> DrawingBackend for GlyphText<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        (iw, ih): (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, (iw, ih), src)
    }

    /// Anchoring and rotation as plotters' default `draw_text` does, over plotters' own
    /// layout box (the pen advances with kerning, as plotters measures it); the glyphs are
    /// placed at their true outline bounds, and the baseline so that capitals are centred in
    /// the box.
    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let font_error =
            |e: Box<dyn std::error::Error + Send + Sync>| DrawingErrorKind::FontError(e);
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| font_error(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let font = FontRef::try_from_slice(self.font).map_err(|e| font_error(Box::new(e)))?;
        let font = font.as_scaled(style.size() as f32);
        let cap_height = font
            .outline_glyph(font.scaled_glyph('H'))
            .map_or(0.7 * font.ascent(), |h| h.px_bounds().height());
        let baseline = (height as f32 + cap_height) / 2.0;
        let transform = style.transform();
        let mut pen = 0.0f32;
        let mut previous = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(previous) = previous {
                pen += font.kern(previous, id);
            }
            previous = Some(id);
            let glyph = id.with_scale_and_position(font.scale(), point(pen, baseline));
            pen += font.h_advance(id);
            let Some(outline) = font.outline_glyph(glyph) else {
                continue; // a space
            };
            let bounds = outline.px_bounds();
            let mut result = Ok(());
            outline.draw(|x, y, coverage| {
                if result.is_err() || coverage <= 0.0 {
                    return;
                }
                let (x, y) = transform.transform(
                    bounds.min.x as i32 + x as i32 + dx,
                    bounds.min.y as i32 + y as i32 + dy,
                );
                result = self
                    .inner
                    .draw_pixel((pos.0 + x, pos.1 + y), color.mix(coverage.into()));
            });
            result?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use plotters::prelude::*;

    use super::*;
    use crate::plot::figure::{register_font, FONT};

    /// The leftmost inked column of `text` drawn at x = 10 in a 40-pixel font.
    fn ink_start(text: &str) -> usize {
        register_font().unwrap();
        let (w, h) = (200, 100);
        let mut pixels = vec![255u8; w * h * 3];
        {
            let inner = BitMapBackend::with_buffer(&mut pixels, (w as u32, h as u32));
            let root = GlyphText { inner, font: FONT }.into_drawing_area();
            root.draw(&Text::new(text, (10, 20), ("sans-serif", 40).into_font()))
                .unwrap();
            root.present().unwrap();
        }
        let inked = |x: usize| (0..h).any(|y| pixels[(y * w + x) * 3] < 128);
        (0..w).find(|&x| inked(x)).expect("the text is drawn")
    }

    #[test]
    fn glyphs_keep_their_side_bearing() {
        let font = FontRef::try_from_slice(FONT).unwrap();
        let font = font.as_scaled(40.0);
        // Dropping the bearing would start the ink at 10, more than a pixel off.
        assert!(font.h_side_bearing(font.glyph_id('l')) > 2.0);
        for c in ['l', 'i', 'H'] {
            let bearing = font.h_side_bearing(font.glyph_id(c));
            let start = ink_start(&c.to_string()) as f32;
            assert!(
                (start - (10.0 + bearing)).abs() <= 1.0,
                "{c}: ink starts at {start}, expected 10 + {bearing}"
            );
        }
    }
}

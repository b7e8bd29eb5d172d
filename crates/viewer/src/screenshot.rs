//! Offscreen rendering of the viewer to a PNG (`--screenshot`), with egui_kittest's wgpu
//! renderer: no window and no display server are needed, a software rasteriser will do.

use std::path::Path;
use std::time::Duration;

use egui_kittest::Harness;

use crate::{ViewerApp, ViewerError};

/// How long offscreen rendering waits for decoding and frame loading.
pub const READY_TIMEOUT: Duration = Duration::from_secs(600);

/// A test harness around `app`, `size` points large (1 pixel a point), rendering with wgpu.
pub fn harness(app: ViewerApp, size: [f32; 2]) -> Harness<'static, ViewerApp> {
    Harness::builder()
        .with_size(size)
        .with_pixels_per_point(1.0)
        .with_render_cursor(false)
        .wgpu()
        .build_ui_state(|ui, app: &mut ViewerApp| app.ui(ui), app)
}

/// Renders `app` (after decoding up to its frame and loading its pixels) to `out` as a PNG.
pub fn render_png(mut app: ViewerApp, size: [f32; 2], out: &Path) -> Result<(), ViewerError> {
    app.wait_ready(READY_TIMEOUT)
        .map_err(|reason| ViewerError::Render { reason })?;
    let mut h = harness(app, size);
    // A few passes: panels settle their sizes, the texture is uploaded, plots fit their data.
    h.run_steps(4);
    let img = h
        .render()
        .map_err(|reason| ViewerError::Render { reason })?;
    img.save(out).map_err(|source| ViewerError::Png {
        path: out.to_path_buf(),
        source,
    })
}

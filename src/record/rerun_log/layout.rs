//! The default viewer layouts (blueprints) sent with every recording.
//!
//! 3-D run: the 3-D view of `world` on the left; velocity, contact forces and
//! the stick/slip lanes stacked in the middle; the Poincaré plane over the
//! summary on the right. Reduced-order run: the same without the 3-D view.

use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, StateTimelineView,
    TextDocumentView, TimeSeriesView, Vertical,
};

fn plots() -> ContainerLike {
    Vertical::new([
        TimeSeriesView::new("Velocity (m/s)")
            .with_origin("/plots/velocity")
            .into(),
        TimeSeriesView::new("Contact forces (N)")
            .with_origin("/plots/force")
            .into(),
        StateTimelineView::new("Stick / slip")
            .with_origin("/states")
            .into(),
    ])
    .into()
}

fn results() -> ContainerLike {
    Vertical::new([
        Spatial2DView::new("Poincaré map (mm/s)")
            .with_origin("/poincare")
            .into(),
        TextDocumentView::new("Summary")
            .with_origin("/summary")
            .into(),
    ])
    .into()
}

/// Layout of a 3-D run.
pub fn engine_layout() -> Blueprint {
    Blueprint::new(
        Horizontal::new([
            Spatial3DView::new("Device").with_origin("/world").into(),
            plots(),
            results(),
        ])
        .with_column_shares([0.4, 0.35, 0.25]),
    )
    .with_auto_views(false)
}

/// Layout of a reduced-order run.
pub fn rom_layout() -> Blueprint {
    Blueprint::new(Horizontal::new([plots(), results()]).with_column_shares([0.6, 0.4]))
        .with_auto_views(false)
}

//! The default viewer layouts (blueprints) sent with every recording.
//!
//! 3-D run: the 3-D view of `world` on the left; body velocity (3-D and
//! ROM), tip velocities, contact forces and the stick/slip lanes stacked in
//! the middle; the Poincaré plane over the summary on the right; the time
//! panel on `sim_time`, the blueprint and selection panels collapsed.
//! Reduced-order run: the same without the 3-D view.

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView,
    Spatial3DView, StateTimelineView, TextDocumentView, TimePanel, TimeSeriesView, Vertical,
};

fn plots(voltage: bool) -> ContainerLike {
    let mut views: Vec<ContainerLike> = vec![
        TimeSeriesView::new("Body velocity (m/s)")
            .with_origin("/plots/velocity")
            .into(),
        TimeSeriesView::new("Tip velocity (m/s)")
            .with_origin("/plots/tip")
            .into(),
        TimeSeriesView::new("Contact forces (N)")
            .with_origin("/plots/force")
            .into(),
        StateTimelineView::new("Stick / slip")
            .with_origin("/states")
            .into(),
    ];
    if voltage {
        views.insert(
            2,
            TimeSeriesView::new("Actuator voltage (V)")
                .with_origin("/plots/voltage")
                .into(),
        );
    }
    Vertical::new(views).into()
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

fn panels(b: Blueprint) -> Blueprint {
    b.with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline("sim_time"))
}

/// Layout of a 3-D run (`voltage`: with the actuator-voltage plot of
/// voltage-driven tips).
pub fn engine_layout(voltage: bool) -> Blueprint {
    panels(Blueprint::new(
        Horizontal::new([
            Spatial3DView::new("Device").with_origin("/world").into(),
            plots(voltage),
            results(),
        ])
        .with_column_shares([0.4, 0.35, 0.25]),
    ))
}

/// Layout of a reduced-order run.
pub fn rom_layout() -> Blueprint {
    panels(Blueprint::new(
        Horizontal::new([plots(false), results()]).with_column_shares([0.6, 0.4]),
    ))
}

/// Layout of a closed-loop run (`piezostep control`): position, the
/// error (`position`: a move) or the interval velocity, the commands and
/// the mode lane, beside the summary.
pub fn control_layout(position: bool) -> Blueprint {
    let middle = if position {
        TimeSeriesView::new("True position − target (m)").with_origin("/plots/error")
    } else {
        TimeSeriesView::new("Interval mean velocity (m/s)").with_origin("/plots/velocity")
    };
    panels(Blueprint::new(
        Horizontal::new([
            Vertical::new([
                TimeSeriesView::new("Position (m)")
                    .with_origin("/plots/position")
                    .into(),
                middle.into(),
                TimeSeriesView::new("Command: amplitude scale, deflection (m)")
                    .with_origin("/plots/command")
                    .into(),
                StateTimelineView::new("Mode").with_origin("/states").into(),
            ])
            .into(),
            TextDocumentView::new("Summary")
                .with_origin("/summary")
                .into(),
        ])
        .with_column_shares([0.7, 0.3]),
    ))
}

/// Layout of a continuation (`piezostep continue`): the bifurcation
/// diagram over the summary.
pub fn diagram_layout() -> Blueprint {
    panels(Blueprint::new(
        Vertical::new([
            Spatial2DView::new("Bifurcation diagram: mean velocity (mm/s) against the key")
                .with_origin("/diagram")
                .into(),
            TextDocumentView::new("Summary")
                .with_origin("/summary")
                .into(),
        ])
        .with_row_shares([0.75, 0.25]),
    ))
}

//! The recording of a 3-D run (`piezostep run`). Entity paths:
//!
//! | entity | archetype | content |
//! |---|---|---|
//! | `world` | ViewCoordinates | right-handed, z up: the device frame, y the drive direction |
//! | `world/track` | Boxes3D | the flat track under a free-standing device (tripod) |
//! | `world/links/<link>` | Transform3D | the URDF link frame in the world at every logged step (static for links of fixed bodies) |
//! | `world/links/<link>/<visual>` | Boxes3D, Ellipsoids3D, Cylinders3D, Capsules3D, Mesh3D | the link's URDF visual geometry (static, in the link frame) |
//! | `world/contacts/<contact>` | Points3D | the contact point (world), green while sticking, red while slipping |
//! | `world/contacts/<contact>/normal` | Arrows3D | normal force on the tip's body, drawn at the scale in `summary` |
//! | `world/contacts/<contact>/friction` | Arrows3D | friction force on the tip's body, same scale, coloured like the point |
//! | `plots/velocity/body` | Scalars | body centre-of-mass velocity along y, m/s (`engine_body.csv` `vy`) |
//! | `plots/velocity/measured`, `plots/position/measured`, `plots/position/true` | Scalars | with an `[instrument]`: the run's last periods through the chain, and the true position on the same samples |
//! | `plots/velocity/rom` | Scalars | the reduced-order model from rest, m/s (`rom_vy`) |
//! | `plots/tip/<contact>` | Scalars | the tip's velocity along y relative to its body, m/s (`engine_contacts.csv` `tip_vy`) |
//! | `plots/force/normal/<contact>` | Scalars | normal force, N (`normal`) |
//! | `plots/force/friction/<contact>` | Scalars | friction force along y, N (`fy`) |
//! | `plots/stick/<contact>` | Scalars | 1 sticking, 0 slipping (`stick`) |
//! | `plots/attitude/{yaw,pitch,roll}` | Scalars | body attitude, rad |
//! | `states/<contact>` | StateChange | `stick` / `slip` lanes |
//! | `poincare/3d/offset_<k>` | Points2D | (X, P\[X\]) of the 3-D engine's own k-th map, mm/s |
//! | `poincare/3d_iterates` | Points2D | the 3-D run's cycle-to-cycle iterates from rest, mm/s |
//! | `poincare/...`, `summary` | see [`super::rom`] | the ROM's maps, the diagonal and the summary |
//!
//! Rows are the engine's logged frames (`--log-every` steps apart), on the
//! `sim_time` (s, 0 when driving starts) and `step` timelines; contact
//! entities have rows only while the contact touches.

use super::columns::{colour, series, stick_states, Index};
use super::geometry::{log_link_visuals, transform};
use super::results::{log_poincare, log_summary_text, Poincare3d};
use super::{log_error, path_part, RecordError};
use crate::engine::contacts::ContactSample;
use crate::job::engine::{EngineReport, EngineSummary};
use nalgebra::Isometry3;
use rerun::{Color, RecordingStream};

/// Log a finished 3-D job.
pub fn log_engine_report(rec: &RecordingStream, report: &EngineReport) -> Result<(), RecordError> {
    let run = &report.run;
    let index = Index {
        sim_time: run.frames.iter().map(|f| run.records[f.step].t).collect(),
        step: Some(run.frames.iter().map(|f| f.step as i64).collect()),
    };
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
        .map_err(log_error)?;
    if report.setup.track {
        // The engine's track slab: top face z = 0 (see engine::build).
        rec.log_static(
            "world/track",
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [(0.0, 0.0, -0.0005)],
                [(0.05, 0.05, 0.0005)],
            )
            .with_colors([Color::from_rgb(90, 90, 90)])
            .with_fill_mode(rerun::components::FillMode::Solid),
        )
        .map_err(log_error)?;
    }
    log_links(rec, report, &index)?;
    let scale = force_scale(report);
    log_contacts(rec, report, &index, scale)?;
    log_body_series(rec, report, &index)?;
    if let Some(m) = &report.measured {
        // Series measured on the run's own samples are on its clock; a
        // repeated last cycle starts at that cycle.
        let offset = if m
            .series
            .t
            .last()
            .is_some_and(|&t| t <= run.records.last().map_or(0.0, |r| r.t) + 1e-9)
        {
            0.0
        } else {
            let per = (report.setup.actuators[0].drive.period() / run.dt).round() as usize;
            ((run.records.len() - 1) / per * per - per) as f64 * run.dt
        };
        super::columns::measured_series(rec, m, offset)?;
    }
    let observed = observed_iterates(report);
    log_poincare(
        rec,
        report.rom.as_ref().map_or(&[], |r| r.maps.as_slice()),
        &report.maps,
        Some(Poincare3d { points: &observed }),
    )?;
    log_summary_text(rec, &summary_markdown(&report.summary, scale))
}

/// Link transforms: body pose × link frame in the body, per frame.
fn log_links(
    rec: &RecordingStream,
    report: &EngineReport,
    index: &Index,
) -> Result<(), RecordError> {
    let run = &report.run;
    let d = &report.setup.description;
    for (l, place) in run.links.iter().enumerate() {
        let entity = format!("world/links/{}", path_part(&d.links[l].name));
        let radius_scale = place
            .actuator
            .map_or(1.0, |a| report.setup.actuators[a].radius_scale);
        log_link_visuals(rec, &report.setup, l, radius_scale, &entity)?;
        let pose = |f: &crate::engine::run::Frame| f.bodies[place.body] * place.in_body;
        if place.fixed {
            rec.log_static(entity.as_str(), &transform(&pose(&run.frames[0])))
                .map_err(log_error)?;
            continue;
        }
        let poses: Vec<Isometry3<f64>> = run.frames.iter().map(pose).collect();
        let columns = rerun::Transform3D::update_fields()
            .with_many_translation(poses.iter().map(|p| {
                let t = p.translation.vector;
                [t.x as f32, t.y as f32, t.z as f32]
            }))
            .with_many_quaternion(poses.iter().map(|p| {
                let q = p.rotation.coords;
                rerun::Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32])
            }))
            .columns_of_unit_batches()
            .map_err(log_error)?;
        rec.send_columns(entity.as_str(), index.columns(), columns)
            .map_err(log_error)?;
    }
    Ok(())
}

/// Arrow length per newton, m/N: the largest mean normal force is drawn at
/// about 40 % of the distance between the farthest contacts, rounded down
/// to 1, 2 or 5 × 10ⁿ so the scale reads easily.
pub fn force_scale(report: &EngineReport) -> f64 {
    let run = &report.run;
    let touched: Vec<usize> = (0..run.contact_names.len())
        .filter(|&i| run.contact_touched[i])
        .collect();
    let last = &run.frames[run.frames.len() - 1].contacts;
    let mut span: f64 = 0.0;
    for &i in &touched {
        for &j in &touched {
            let d: f64 = (0..3)
                .map(|k| (last[i].point[k] - last[j].point[k]).powi(2))
                .sum();
            span = span.max(d.sqrt());
        }
    }
    let n_max = report
        .summary
        .contacts
        .iter()
        .map(|c| c.mean_normal_force)
        .fold(0.0, f64::max);
    if span <= 0.0 || n_max <= 0.0 {
        return 0.01;
    }
    let raw = 0.4 * span / n_max;
    let decade = 10f64.powf(raw.log10().floor());
    let mantissa = [5.0, 2.0, 1.0]
        .into_iter()
        .find(|m| m * decade <= raw)
        .unwrap_or(1.0);
    mantissa * decade
}

fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

fn log_contacts(
    rec: &RecordingStream,
    report: &EngineReport,
    index: &Index,
    scale: f64,
) -> Result<(), RecordError> {
    let run = &report.run;
    for (i, name) in run.contact_names.iter().enumerate() {
        if !run.contact_touched[i] {
            continue;
        }
        let rows: Vec<usize> = (0..run.frames.len())
            .filter(|&k| run.frames[k].contacts[i].touching)
            .collect();
        let samples: Vec<&ContactSample> =
            rows.iter().map(|&k| &run.frames[k].contacts[i]).collect();
        let at = index.select(&rows);
        let part = path_part(name);
        let state_colour =
            |s: &&ContactSample| rgb(if s.stick { colour::STICK } else { colour::SLIP });
        let base = format!("world/contacts/{part}");
        let points = rerun::Points3D::update_fields()
            .with_positions(samples.iter().map(|s| f32x3(s.point)))
            .with_colors(samples.iter().map(state_colour))
            .with_radii(samples.iter().map(|_| rerun::Radius::new_ui_points(5.0)))
            .columns_of_unit_batches()
            .map_err(log_error)?;
        rec.send_columns(base.as_str(), at.columns(), points)
            .map_err(log_error)?;
        let normal = rerun::Arrows3D::update_fields()
            .with_origins(samples.iter().map(|s| f32x3(s.point)))
            .with_vectors(
                samples
                    .iter()
                    .map(|s| f32x3(s.normal.map(|n| n * s.normal_force * scale))),
            )
            .with_colors(samples.iter().map(|_| rgb(colour::NORMAL)))
            .columns_of_unit_batches()
            .map_err(log_error)?;
        rec.send_columns(format!("{base}/normal"), at.columns(), normal)
            .map_err(log_error)?;
        let friction = rerun::Arrows3D::update_fields()
            .with_origins(samples.iter().map(|s| f32x3(s.point)))
            .with_vectors(samples.iter().map(|s| f32x3(s.friction.map(|f| f * scale))))
            .with_colors(samples.iter().map(state_colour))
            .columns_of_unit_batches()
            .map_err(log_error)?;
        rec.send_columns(format!("{base}/friction"), at.columns(), friction)
            .map_err(log_error)?;
        let tint = colour::TIPS[i % colour::TIPS.len()];
        series(
            rec,
            &format!("plots/tip/{part}"),
            &format!("tip {name}"),
            tint,
            &at,
            samples.iter().map(|s| s.tip_velocity[1]),
        )?;
        series(
            rec,
            &format!("plots/force/normal/{part}"),
            &format!("N {name}"),
            tint,
            &at,
            samples.iter().map(|s| s.normal_force),
        )?;
        series(
            rec,
            &format!("plots/force/friction/{part}"),
            &format!("F_y {name}"),
            tint,
            &at,
            samples.iter().map(|s| s.friction[1]),
        )?;
        series(
            rec,
            &format!("plots/stick/{part}"),
            &format!("stick {name}"),
            tint,
            &at,
            samples.iter().map(|s| if s.stick { 1.0 } else { 0.0 }),
        )?;
        let stick: Vec<bool> = samples.iter().map(|s| s.stick).collect();
        stick_states(rec, &format!("states/{part}"), &at, &stick)?;
    }
    Ok(())
}

fn log_body_series(
    rec: &RecordingStream,
    report: &EngineReport,
    index: &Index,
) -> Result<(), RecordError> {
    let run = &report.run;
    let records: Vec<_> = run.frames.iter().map(|f| run.records[f.step]).collect();
    series(
        rec,
        "plots/velocity/body",
        "3-D body",
        colour::ENGINE,
        index,
        records.iter().map(|r| r.velocity[1]),
    )?;
    if let Some(v) = &report.rom_velocity {
        series(
            rec,
            "plots/velocity/rom",
            "reduced-order model",
            colour::ROM,
            index,
            v.iter().copied(),
        )?;
    }
    // The voltage each voltage-driven actuator is played, per signal.
    let mut seen = Vec::new();
    for (a, act) in report.setup.actuators.iter().enumerate() {
        let Some(d) = act.dynamics.as_ref().filter(|d| !seen.contains(&d.signal)) else {
            continue;
        };
        seen.push(d.signal);
        series(
            rec,
            &format!("plots/voltage/signal_{}", d.signal + 1),
            &format!("V signal {} ({})", d.signal + 1, act.joint),
            colour::TIPS[a % colour::TIPS.len()],
            index,
            records.iter().map(|r| d.volts.at(r.t)),
        )?;
    }
    for (k, name) in ["yaw", "pitch", "roll"].into_iter().enumerate() {
        series(
            rec,
            &format!("plots/attitude/{name}"),
            name,
            colour::TIPS[k + 1],
            index,
            records.iter().map(|r| r.attitude[k]),
        )?;
    }
    Ok(())
}

/// The 3-D run's Poincaré iterates: body velocity at the start of each
/// drive cycle against that at the start of the next, m/s.
fn observed_iterates(report: &EngineReport) -> Vec<(f64, f64)> {
    let run = &report.run;
    let period = report.setup.actuators[0].drive.period();
    let per_cycle = (period / run.dt).round() as usize;
    let starts: Vec<f64> = run
        .records
        .iter()
        .step_by(per_cycle.max(1))
        .map(|r| r.velocity[1])
        .collect();
    starts.windows(2).map(|w| (w[0], w[1])).collect()
}

fn summary_markdown(s: &EngineSummary, scale: f64) -> String {
    let mut md = format!(
        "# piezostep run — {}\n\nModel `{}`, {} steps of {:e} s ({:.1} s wall time).\n\n\
         | key | 3-D | ROM | (3-D − ROM)/ROM |\n|---|---|---|---|\n",
        s.scene, s.model, s.steps, s.dt, s.wall_time
    );
    let rom: Vec<(&str, Option<f64>)> = s.rom.as_ref().map_or_else(Vec::new, |r| r.fields());
    for (k, v) in s.core.fields() {
        let r = rom.iter().find(|(rk, _)| *rk == k).and_then(|(_, v)| *v);
        let e = s.relative_error.get(k);
        md += &format!(
            "| {k} | {} | {} | {} |\n",
            v.map_or("—".into(), |x| format!("{x:.6e}")),
            r.map_or("—".into(), |x| format!("{x:.6e}")),
            e.map_or("—".into(), |x| format!("{:+.3} %", x * 100.0))
        );
    }
    if let Some(e) = &s.rom_error {
        md += &format!("\nNo ROM comparison: {e}\n");
    }
    md += &format!(
        "\n3-D effects: sinking {:.3e} m, yaw {:.3e} rad, lateral drift {:.3e} m, pitch {:.3e} rad, roll {:.3e} rad.\n\n\
         | contact | mean N (N) | load share | mean F_y (N) | stick fraction |\n|---|---|---|---|---|\n",
        s.effects.sinking, s.effects.yaw, s.effects.lateral_drift, s.effects.pitch, s.effects.roll
    );
    for c in &s.contacts {
        md += &format!(
            "| {} | {:.5e} | {:.4} | {:.5e} | {:.4} |\n",
            c.name, c.mean_normal_force, c.load_share, c.mean_friction_y, c.stick_fraction
        );
    }
    md += &format!(
        "\nForce arrows: {:.3} mm per mN ({scale:e} m/N). Velocities in the plots are m/s along y; \
         the Poincaré plane is in mm/s.\n",
        scale
    );
    md
}

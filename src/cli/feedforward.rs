//! `piezostep feedforward SCENE --method …`: the feedforward voltages of a
//! scene at its DAC rate, as a CSV a scene can play (`input = "file"`), with
//! a JSON summary of limits and predicted tracking.

use super::Failure;
use crate::job::voltage::{actuator_plant, feedforward_job, model_frf};
use crate::piezo::signal::write_voltage_csv;
use crate::plan::Plan;
use crate::scene::{load_scene, InputName};
use std::path::PathBuf;

/// Feedforward methods of MODEL §3–4.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum MethodArg {
    /// V_DC = y/K_DC (static gain only).
    Dc,
    /// V_piezo: inversion of the tip dynamics.
    Inverse,
    /// V_piezo + V_friction (steady friction of the prescribed-tip model).
    #[value(name = "inverse+friction")]
    InverseFriction,
    /// Optimal inverse with coupling (FFT, MODEL §4 weights, pre/post-actuation).
    Optimal,
    /// The optimal inverse prepared as in the lab (MODEL §7B, `voltage.lab`).
    Lab,
}

/// `feedforward` options.
#[derive(Debug, clap::Args)]
pub struct FeedforwardArgs {
    /// Scene file, e.g. scenes/stage_voltage.toml.
    pub scene: PathBuf,
    /// Method.
    #[arg(long, value_enum)]
    pub method: MethodArg,
    /// CSV to write [default: out/SCENE_NAME/feedforward_METHOD.csv]; the
    /// summary goes next to it with the extension .json.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// DAC sample rate, Hz [default: the scene's voltage.dac_rate].
    #[arg(long, value_name = "HZ")]
    pub dac_rate: Option<f64>,
    /// Clip the voltages to the scene's voltage.range.
    #[arg(long)]
    pub clip: bool,
    /// Also write the modal model's frequency response (the CSV format
    /// voltage.frf reads) to this file.
    #[arg(long, value_name = "FILE")]
    pub frf_out: Option<PathBuf>,
    /// Override a scene value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Print only the JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

pub(super) fn run(args: &FeedforwardArgs) -> Result<(), Failure> {
    let mut sets = args.sets.clone();
    if let Some(r) = args.dac_rate {
        sets.push(format!("voltage.dac_rate={r}"));
    }
    if args.clip {
        sets.push("voltage.clip=true".into());
    }
    let plan = Plan::resolve(&load_scene(&args.scene, &sets)?, &args.scene)?;
    let name = match args.method {
        MethodArg::Dc => InputName::Dc,
        MethodArg::Inverse => InputName::Inverse,
        MethodArg::InverseFriction => InputName::InverseFriction,
        MethodArg::Optimal => InputName::Optimal,
        MethodArg::Lab => InputName::Lab,
    };
    let (signals, summary) = feedforward_job(&plan, name)?;
    let csv = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("out").join(&plan.name).join(format!(
            "feedforward_{}.csv",
            summary.method.replace('+', "_")
        ))
    });
    if let Some(dir) = csv.parent().filter(|d| !d.as_os_str().is_empty()) {
        super::create_dir(dir)?;
    }
    write_voltage_csv(&csv, &signals)?;
    let json = csv.with_extension("json");
    let text = serde_json::to_string_pretty(&summary).expect("summary serializes");
    super::write_file(&json, &text)?;
    if let Some(frf) = &args.frf_out {
        let plant = actuator_plant(&plan.device.nominal.actuators)?;
        let f_max = 4.0 * plant.tips.iter().map(|t| t.omega).fold(0.0, f64::max)
            / (2.0 * std::f64::consts::PI);
        model_frf(&plant, f_max, 4001)
            .write(frf)
            .map_err(|e| super::write_failure(frf, e))?;
    }
    if args.json {
        println!("{text}");
        return Ok(());
    }
    println!(
        "piezostep feedforward — scene '{}', method {}, {} samples per period at {:.0} Hz, coupling {}",
        summary.scene, summary.method, summary.samples, summary.dac_rate, summary.coupling
    );
    for (i, r) in summary.voltage_range.iter().enumerate() {
        println!(
            "  signal {}: {:+.3} … {:+.3} V; steady tracking error {:.3} % of the stroke unloaded, {:.3} % under friction (V_DC: {:.3} %)",
            i + 1,
            r[0],
            r[1],
            summary.tracking_unloaded[i] * 100.0,
            summary.tracking_loaded[i] * 100.0,
            summary.dc_tracking_unloaded[i] * 100.0
        );
    }
    if let Some(w) = summary.window_error {
        println!(
            "  pre/post-actuation window: played period within {:.2e} of the periodic solution",
            w
        );
    }
    for l in &summary.limits {
        if let Some(w) = l.warning() {
            println!("  {w}");
        }
    }
    println!("  voltages {}  summary {}", csv.display(), json.display());
    Ok(())
}

//! `piezostep select EXPERIMENT`: choose among an experiment's model
//! variants (its `[select]`) by how well each predicts the points it was
//! not fitted on.

use super::Failure;
use crate::experiment::Experiment;
use crate::study::select::{best_scene, select, spec, write_selection};
use std::path::PathBuf;

/// `select` options.
#[derive(Debug, clap::Args)]
pub struct SelectArgs {
    /// Experiment file with a [select] section, e.g. experiments/tripod_velocity.toml.
    pub experiment: PathBuf,
    /// Also write the best variant's calibrated scene to this file (its
    /// `extends` made relative to it), e.g. scenes/lab/tripod.toml.
    #[arg(long, value_name = "FILE")]
    pub write_scene: Option<PathBuf>,
    /// Output and progress options.
    #[command(flatten)]
    pub output: super::OutputArgs,
}

pub(super) fn run(args: &SelectArgs) -> Result<(), Failure> {
    let exp = Experiment::load(&args.experiment)?;
    let spec = spec(&exp)?;
    let spinner = super::spinner(
        args.output.quiet || args.output.json,
        "fitting the variants",
    );
    let sel = select(&exp, spec, &|name| {
        spinner.set_message(format!("variant: {name}"))
    })
    .map_err(super::in_file(&args.experiment))?;
    spinner.finish_and_clear();
    let dir = args
        .output
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/select").join(&exp.file.name));
    let mut written = write_selection(&sel, &dir)?;
    if let Some(file) = &args.write_scene {
        let parent = file
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        match best_scene(&exp, &sel, parent)? {
            Some(text) => {
                super::write_file(file, text)?;
                written.push(file.clone());
            }
            None => {
                return Err(Failure {
                    code: 1,
                    message: format!(
                        "{}: no variant could be evaluated, so no scene was written to {}",
                        args.experiment.display(),
                        file.display()
                    ),
                })
            }
        }
    }
    if args.output.json {
        println!("{}", std::fs::read_to_string(&written[0])?);
        return Ok(());
    }
    println!(
        "piezostep select — {} ({} variants, {:.0} s); best by leave-one-out: {}",
        sel.experiment,
        sel.variants.len(),
        sel.wall_time,
        sel.best.as_deref().unwrap_or("none")
    );
    for v in &sel.variants {
        match &v.error {
            Some(e) => println!("  {:<40} failed: {e}", v.name),
            None => println!(
                "  {:<40} χ² {:>8.2} ({} dof)  AIC {:>8.2}  BIC {:>8.2}  CV {:>8.2}",
                v.name, v.chi2, v.dof, v.aic, v.bic, v.cv_score
            ),
        }
    }
    for p in &written {
        println!("  wrote {}", p.display());
    }
    Ok(())
}

//! `piezostep inspect MODEL.urdf`: the link/joint tree, masses, and which
//! joints a scene may drive.

use super::Failure;
use crate::model::{load_urdf, DeviceDescription, JointKind};
use std::path::Path;

pub(super) fn run(path: &Path) -> Result<(), Failure> {
    let d = load_urdf(path).map_err(|e| Failure {
        code: 2,
        message: e.to_string(),
    })?;
    println!(
        "{} ({}): {} links, {} joints, total mass {:.4} g",
        d.name,
        path.display(),
        d.links.len(),
        d.joints.len(),
        d.total_mass() * 1e3
    );
    print_link(&d, d.root, "", "");
    let drivable: Vec<&str> = d.drivable_joints().map(|j| j.name.as_str()).collect();
    println!(
        "drivable joints (prismatic, for [engine.actuators]): {}",
        drivable.join(", ")
    );
    Ok(())
}

fn print_link(d: &DeviceDescription, link: usize, lead: &str, indent: &str) {
    let l = &d.links[link];
    println!(
        "{lead}{}  {:.4} g, {} collision, {} visual",
        l.name,
        l.inertial.mass * 1e3,
        l.collisions.len(),
        l.visuals.len()
    );
    let children: Vec<_> = d.child_joints(link).collect();
    for (k, j) in children.iter().enumerate() {
        let last = k + 1 == children.len();
        let (branch, next) = if last {
            ("└─ ", "   ")
        } else {
            ("├─ ", "│  ")
        };
        let kind = match j.kind {
            JointKind::Fixed => "fixed".to_string(),
            JointKind::Floating => "floating".to_string(),
            JointKind::Continuous => format!("continuous about {:?}", j.axis.as_ref().as_slice()),
            JointKind::Revolute | JointKind::Prismatic => {
                let (lo, hi) = j.limits.unwrap_or((0.0, 0.0));
                format!(
                    "{:?} along {:?}, limits [{lo:e}, {hi:e}]",
                    j.kind,
                    j.axis.as_ref().as_slice()
                )
                .to_lowercase()
            }
        };
        let lead = format!("{indent}{branch}{} ({kind}) → ", j.name);
        print_link(d, j.child, &lead, &format!("{indent}{next}"));
    }
}

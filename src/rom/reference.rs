//! A plain fixed-step integrator of the same friction law, kept only to
//! cross-check the event-driven one (it is first-order accurate in `dt` and
//! thousands of times slower).
//!
//! Each step: the slipping contacts apply their kinetic force; a contact
//! group (contacts whose tips move identically, as both stacks at φ = 0)
//! that is sticking, or whose sliding velocity would change sign during the
//! step, is offered the force that would put the body exactly on its tip at
//! the end of the step. If that force is within the group's `Σ μ_s N` it
//! sticks, else it slips with `μ_k N` in the direction of that force.

use super::system::{ContactState, FrictionSystem};

/// Body state sampled at the end of each drive period.
#[derive(Clone, Debug, Default)]
pub struct FixedStepRun {
    /// Position at each period boundary (index 0 = start), m.
    pub position: Vec<f64>,
    /// Velocity at each period boundary, m/s.
    pub velocity: Vec<f64>,
}

/// Integrate `cycles` periods from rest at `t = 0` with step `dt` (s).
pub fn fixed_step(sys: &FrictionSystem, cycles: usize, dt: f64) -> FixedStepRun {
    let period = sys.period();
    let steps_per_cycle = (period / dt).round().max(1.0) as usize;
    let dt = period / steps_per_cycle as f64;
    let groups = identical_groups(sys);
    let mut states = vec![ContactState::Slip(1.0); sys.contacts.len()];
    let (mut y, mut v) = (0.0, 0.0);
    let mut out = FixedStepRun {
        position: vec![0.0],
        velocity: vec![0.0],
    };
    for cycle in 0..cycles {
        for step in 0..steps_per_cycle {
            let t = (cycle * steps_per_cycle + step) as f64 * dt;
            let v_next = step_velocity(sys, &groups, &mut states, t, dt, v);
            y += 0.5 * (v + v_next) * dt;
            v = v_next;
        }
        out.position.push(y);
        out.velocity.push(v);
    }
    out
}

/// Contacts whose tips follow the same waveform with the same phase.
fn identical_groups(sys: &FrictionSystem) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, c) in sys.contacts.iter().enumerate() {
        let same = |g: &Vec<usize>| {
            let d = &sys.contacts[g[0]].tip;
            d.phase() == c.tip.phase()
                && d.direction() == c.tip.direction()
                && d.amplitude() == c.tip.amplitude()
        };
        match groups.iter_mut().find(|g| same(g)) {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

fn step_velocity(
    sys: &FrictionSystem,
    groups: &[Vec<usize>],
    states: &mut [ContactState],
    t: f64,
    dt: f64,
    v: f64,
) -> f64 {
    let tip_now: Vec<f64> = sys.contacts.iter().map(|c| c.tip.velocity(t)).collect();
    let tip_next: Vec<f64> = sys
        .contacts
        .iter()
        .map(|c| c.tip.velocity(t + dt))
        .collect();
    for (i, s) in states.iter_mut().enumerate() {
        let rel = v - tip_now[i];
        if let ContactState::Slip(_) = s {
            if rel != 0.0 {
                *s = ContactState::Slip(rel.signum());
            }
        }
    }
    let free = |states: &[ContactState]| v + dt * sys.free_acceleration(states);
    let mut v_next = free(states);
    for group in groups {
        let lead = group[0];
        let crosses = match states[lead] {
            ContactState::Stick => true,
            ContactState::Slip(s) => (v_next - tip_next[lead]).signum() != s,
        };
        if !crosses {
            continue;
        }
        // What keeps the body on the tip over the step.
        let accel = (tip_next[lead] - v) / dt;
        let hold = sys.holding_at(group, states, accel);
        if hold.abs() <= sys.static_limit_at(group, sys.net_friction(accel)) {
            for (k, s) in states.iter_mut().enumerate() {
                *s = if group.contains(&k) {
                    ContactState::Stick
                } else {
                    match *s {
                        ContactState::Stick => {
                            ContactState::Slip((tip_next[lead] - tip_next[k]).signum())
                        }
                        slip => slip,
                    }
                };
            }
            return tip_next[lead];
        }
        for &i in group {
            states[i] = ContactState::Slip(-hold.signum());
        }
        v_next = free(states);
    }
    v_next
}

//! Attitude angles and their integration from body rates.
//!
//! Angles follow the protocol's conventions: pitch is the body's long axis above the
//! horizontal (nose up positive), roll is positive right wing down, yaw (heading) positive nose
//! left. They are yaw-pitch-roll (z-y-x) Euler angles of the body-to-world rotation
//! `R = Rz(yaw) Ry(-pitch) Rx(roll)` (with body y to the left, a positive rotation about y
//! lowers the nose, hence the minus). Every rotation has two such triples, `(pitch, roll,
//! yaw)` and `(pi - pitch, roll + pi, yaw + pi)`. The usual one, pitch within +-90 deg, folds
//! pitch back at nose-vertical while roll and yaw jump by 180 deg: a fly pitched 10 deg past
//! vertical would read as pitched 10 deg short of it and rolled upside down. The sensors
//! therefore keep to one branch and change it with hysteresis ([`AttitudeBranch`]): only when
//! the roll on the current branch passes 120 deg. So pitch runs on, continuous, through
//! nose-vertical and upside down (the fly's unstable axis, and the one its large recoveries
//! swing through), and a roll of up to 120 deg reads as roll. Near pitch +-90 deg
//! roll and yaw are ill-defined (gimbal lock); pitch stays exact. For an upright fly these
//! are the angles of the run's `timeseries.csv`.

use glam::{DQuat, DVec3};

/// `(pitch, roll, yaw)`, rad, of a body-to-world rotation, on the branch with roll in
/// [-pi/2, pi/2]; pitch and yaw in (-pi, pi].
pub fn euler_angles(q: DQuat) -> (f64, f64, f64) {
    let usual = usual_euler_angles(q);
    if usual.1.abs() <= 0.5 * std::f64::consts::PI {
        usual
    } else {
        other_branch(usual)
    }
}

/// The usual branch: pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi].
fn usual_euler_angles(q: DQuat) -> (f64, f64, f64) {
    let nose = q.mul_vec3(DVec3::X);
    let pitch = nose.z.clamp(-1.0, 1.0).asin();
    let (roll, yaw) = usual_roll_yaw(q);
    (pitch, roll, yaw)
}

/// The roll and yaw of [`usual_euler_angles`], without the pitch.
fn usual_roll_yaw(q: DQuat) -> (f64, f64) {
    let nose = q.mul_vec3(DVec3::X);
    let left = q.mul_vec3(DVec3::Y);
    let up = q.mul_vec3(DVec3::Z);
    let roll = left.z.atan2(up.z);
    let yaw = nose.y.atan2(nose.x);
    (roll, yaw)
}

/// The other triple of the same rotation.
fn other_branch((pitch, roll, yaw): (f64, f64, f64)) -> (f64, f64, f64) {
    use std::f64::consts::PI;
    (wrap_pi(PI - pitch), wrap_pi(roll + PI), wrap_pi(yaw + PI))
}

/// Which of the two Euler triples an attitude sense reports, kept with hysteresis: the branch
/// changes only when its roll passes `pi/2 + SWITCH_MARGIN_RAD`. Starts on the usual branch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AttitudeBranch {
    flipped: bool,
}

impl AttitudeBranch {
    /// 30 deg: the branch changes at a roll of 120 deg. Chosen on `pid-3axis` in closed loop
    /// (see `circuits/pid-3axis.toml`): 20 deg loses the rolls of 105 deg, 45 deg the pitch
    /// and roll of 45 and 30 deg.
    pub const SWITCH_MARGIN_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

    /// `(pitch, roll, yaw)`, rad, on the branch in use (updated first).
    pub fn angles(&mut self, q: DQuat) -> (f64, f64, f64) {
        let usual = usual_euler_angles(q);
        let limit = 0.5 * std::f64::consts::PI + Self::SWITCH_MARGIN_RAD;
        let current = if self.flipped {
            other_branch(usual)
        } else {
            usual
        };
        if current.1.abs() > limit {
            self.flipped = !self.flipped;
            if self.flipped {
                other_branch(usual)
            } else {
                usual
            }
        } else {
            current
        }
    }

    /// The yaw of [`AttitudeBranch::angles`] (the same bits, the same branch kept), without
    /// the pitch's arcsine.
    pub fn yaw(&mut self, q: DQuat) -> f64 {
        use std::f64::consts::PI;
        let (roll, yaw) = usual_roll_yaw(q);
        let other = |(r, y): (f64, f64)| (wrap_pi(r + PI), wrap_pi(y + PI));
        let limit = 0.5 * PI + Self::SWITCH_MARGIN_RAD;
        let current = if self.flipped {
            other((roll, yaw))
        } else {
            (roll, yaw)
        };
        if current.0.abs() > limit {
            self.flipped = !self.flipped;
            if self.flipped {
                other((roll, yaw)).1
            } else {
                yaw
            }
        } else {
            current.1
        }
    }
}

impl AttitudeBranch {
    /// Updates the branch as [`AttitudeBranch::angles`] and [`AttitudeBranch::yaw`] do (the
    /// same flips, decided by the same roll) and says whether it changed. The roll's
    /// arctangent is taken only where the sign of the body's up axis leaves a doubt: on the
    /// usual branch with up above the horizontal the roll is within +-90 deg, and on the other
    /// branch with up below it the other branch's roll is, so neither can pass the switch at
    /// 120 deg. (The sign is read from the rotation's quadratic form, which is `|q|^2` times
    /// the up axis's height: where it could differ in the last bit from the rotated vector's,
    /// the roll is near 90 deg, far from the switch.)
    pub fn track(&mut self, q: DQuat) -> bool {
        let up_z = q.w * q.w - q.x * q.x - q.y * q.y + q.z * q.z;
        let settled = match self.flipped {
            false => up_z > 0.0,
            true => up_z < 0.0,
        };
        if settled {
            return false;
        }
        let (roll, _) = usual_roll_yaw(q);
        let current = match self.flipped {
            true => wrap_pi(roll + std::f64::consts::PI),
            false => roll,
        };
        if current.abs() > 0.5 * std::f64::consts::PI + Self::SWITCH_MARGIN_RAD {
            self.flipped = !self.flipped;
            return true;
        }
        false
    }

    /// The yaw on the branch in use, which is left as it is ([`AttitudeBranch::yaw`] is
    /// [`AttitudeBranch::track`] then this, bit for bit).
    pub fn yaw_on(self, q: DQuat) -> f64 {
        let nose = q.mul_vec3(DVec3::X);
        let yaw = nose.y.atan2(nose.x);
        match self.flipped {
            true => wrap_pi(yaw + std::f64::consts::PI),
            false => yaw,
        }
    }

    /// Whether the yaw on the branch in use is within 60 deg of zero (the nose's horizontal
    /// direction, turned by 180 deg on the other branch, within 60 deg of the x axis), told
    /// without an arctangent from the rotation's quadratic form (`|q|^2` times the nose's x
    /// and y; the last bit it may differ by moves the 60 deg by far less than the 60 deg
    /// [`TrackedHeading`] keeps from where its rounding could go either way).
    fn yaw_near_zero(self, q: DQuat) -> bool {
        let nx = q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z;
        let ny = 2.0 * (q.x * q.y + q.w * q.z);
        let x = if self.flipped { -nx } else { nx };
        x > 0.0 && 3.0 * x * x > ny * ny
    }
}

/// The branch and the continuous heading of an attitude sense that takes an attitude at every
/// step but reads its heading only at its measurements: at every step the same branch and, when
/// read, the same heading, bit for bit, as [`AttitudeBranch::yaw`] then
/// [`ContinuousYaw::update`] at every step, with the arctangents computed only where the
/// unwrapping needs them.
///
/// Why it is the same: the continuous heading at a step is its branch yaw `v` plus `2 pi n`,
/// `n` rounded from the heading before. While the branch stays and every yaw is within 60 deg
/// of zero, two consecutive yaws differ by less than 120 deg, far from the 180 deg where the
/// rounding could go either way, so `n` stays, and unwrapping the last yaw against any earlier
/// heading of that stretch gives the same `n` and so the same bits. Such steps keep only their
/// attitude (the last one, to read); any other step (a flip, a yaw away from zero) settles the
/// kept one and is unwrapped at once, as before.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackedHeading {
    branch: AttitudeBranch,
    /// The heading up to the last attitude unwrapped.
    yaw: ContinuousYaw,
    /// The last attitude taken and its branch, when it is not yet in `yaw` (every attitude
    /// since the one in `yaw` is of the stretch described above).
    kept: Option<(DQuat, AttitudeBranch)>,
    /// The last attitude taken had its yaw within 60 deg of zero on the branch in use.
    near_zero: bool,
}

impl TrackedHeading {
    /// Takes the attitude of the next step.
    pub fn update(&mut self, q: DQuat) {
        let flipped = self.branch.track(q);
        let near_zero = self.branch.yaw_near_zero(q);
        if near_zero && self.near_zero && !flipped {
            self.kept = Some((q, self.branch));
        } else {
            if let Some((k, b)) = self.kept.take() {
                self.yaw.update(b.yaw_on(k));
            }
            self.yaw.update(self.branch.yaw_on(q));
        }
        self.near_zero = near_zero;
    }

    /// The continuous heading at the last attitude taken, rad (0 before the first).
    pub fn get(&self) -> f64 {
        match self.kept {
            Some((k, b)) => { self.yaw }.update(b.yaw_on(k)),
            None => self.yaw.get(),
        }
    }

    /// The branch in use.
    pub fn branch(&self) -> AttitudeBranch {
        self.branch
    }

    /// [`AttitudeBranch::angles`] on the branch in use, updating it (between two steps: the
    /// leak of the haltere-integrated attitude reads the angles before it relaxes them).
    pub fn angles(&mut self, q: DQuat) -> (f64, f64, f64) {
        let before = self.branch;
        let a = self.branch.angles(q);
        if self.branch != before {
            // The previous attitude's yaw was judged on the other branch.
            self.near_zero = false;
        }
        a
    }
}

/// The body-to-world rotation with these angles, rad.
pub fn from_euler_angles(pitch: f64, roll: f64, yaw: f64) -> DQuat {
    DQuat::from_rotation_z(yaw) * DQuat::from_rotation_y(-pitch) * DQuat::from_rotation_x(roll)
}

/// `a` wrapped into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = a - TAU * (a / TAU).round();
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// The angle congruent to `a` (mod 2 pi) closest to `near`: keeps a heading continuous.
pub fn unwrap_near(a: f64, near: f64) -> f64 {
    use std::f64::consts::TAU;
    a + TAU * ((near - a) / TAU).round()
}

/// Advances a body-to-world rotation by a constant body-frame rate over `dt_s`.
pub fn integrate_body_rate(q: DQuat, omega_body_rad_s: DVec3, dt_s: f64) -> DQuat {
    (q * DQuat::from_scaled_axis(omega_body_rad_s * dt_s)).normalize()
}

/// Body angular velocity from the protocol's rates: `roll_rate = omega_x`,
/// `pitch_rate = -omega_y` (nose up positive), `yaw_rate = omega_z`.
pub fn omega_from_rates(pitch_rate: f64, roll_rate: f64, yaw_rate: f64) -> DVec3 {
    DVec3::new(roll_rate, -pitch_rate, yaw_rate)
}

/// `(pitch_rate, roll_rate, yaw_rate)` of a body angular velocity.
pub fn rates_from_omega(omega_body_rad_s: DVec3) -> (f64, f64, f64) {
    (-omega_body_rad_s.y, omega_body_rad_s.x, omega_body_rad_s.z)
}

/// `(roll, yaw)`, deg, of a series of body-to-world attitudes `[w, x, y, z]`: flyloop's one
/// definition of roll and yaw for every output (summary, plots, viewer), the one the attitude
/// afferents report: the Euler angles of [`AttitudeBranch::angles`] (kept through
/// nose-vertical, the branch changing at a roll of 120 deg), yaw continuous through full turns.
pub fn roll_yaw_series_deg(q_wxyz: &[[f64; 4]]) -> Vec<(f64, f64)> {
    let mut branch = AttitudeBranch::default();
    let mut yaw = ContinuousYaw::default();
    q_wxyz
        .iter()
        .map(|&[w, x, y, z]| {
            let q = DQuat::from_xyzw(x, y, z, w).normalize();
            let (_, r, raw_yaw) = branch.angles(q);
            (r.to_degrees(), yaw.update(raw_yaw).to_degrees())
        })
        .collect()
}

/// A heading that stays continuous across +-pi, updated every step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContinuousYaw {
    yaw_rad: Option<f64>,
}

impl ContinuousYaw {
    pub fn update(&mut self, raw_yaw_rad: f64) -> f64 {
        let y = match self.yaw_rad {
            Some(prev) => unwrap_near(raw_yaw_rad, prev),
            None => raw_yaw_rad,
        };
        self.yaw_rad = Some(y);
        y
    }

    pub fn get(&self) -> f64 {
        self.yaw_rad.unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `yaw` is the yaw of `angles`, bit for bit, and keeps the same branch, through rolls
    /// past the switch and pitches past vertical.
    #[test]
    fn yaw_alone_is_the_yaw_of_the_angles() {
        let (mut a, mut b) = (AttitudeBranch::default(), AttitudeBranch::default());
        let mut flips = 0;
        for i in 0..4000 {
            let t = i as f64 * 0.01;
            let q = from_euler_angles(1.7 * (0.9 * t).sin(), 2.6 * (0.37 * t).sin(), 0.8 * t);
            let before = a;
            let full = a.angles(q);
            assert_eq!(b.yaw(q).to_bits(), full.2.to_bits(), "{i}");
            assert_eq!(a, b, "{i}");
            flips += (a != before) as usize;
        }
        assert!(flips >= 2, "{flips}");
    }

    /// The tracked heading is, at every step, the per-step branch yaw unwrapped at every step,
    /// bit for bit, and keeps the same branch: through full turns (yaw past +-180 deg on both
    /// branches), rolls past the switch, pitches past vertical, slow drifts near zero, and
    /// a relaxation between steps (`angles`) that flips the branch.
    #[test]
    fn the_tracked_heading_is_the_heading_unwrapped_at_every_step() {
        let (mut skipped, mut flips) = (0usize, 0usize);
        for case in 0..4 {
            let mut branch = AttitudeBranch::default();
            let mut cont = ContinuousYaw::default();
            let mut t = TrackedHeading::default();
            for i in 0..6000 {
                let s = i as f64 * 0.01;
                let q = match case {
                    0 => from_euler_angles(1.7 * (0.9 * s).sin(), 2.6 * (0.37 * s).sin(), 0.8 * s),
                    1 => from_euler_angles(
                        0.2 * (3.1 * s).sin(),
                        0.1 * s.sin(),
                        0.3 * (0.5 * s).sin(),
                    ),
                    2 => from_euler_angles(0.05 * s, 0.4 * (0.7 * s).sin(), -2.3 * s),
                    _ => from_euler_angles(1.5 + 0.2 * s.sin(), 3.0 * (0.2 * s).sin(), 1.1 * s),
                };
                if case == 3 && i % 7 == 0 {
                    // Between steps: the angles read and the branch possibly turned.
                    let q2 = from_euler_angles(0.3, 2.2 * (i as f64 * 0.003).sin(), 0.0);
                    let before = branch;
                    assert_eq!(t.angles(q2), branch.angles(q2), "{case} {i}");
                    flips += (branch != before) as usize;
                }
                let before = branch;
                let y = cont.update(branch.yaw(q));
                flips += (branch != before) as usize;
                t.update(q);
                skipped += t.kept.is_some() as usize;
                assert_eq!(t.branch(), branch, "{case} {i}");
                assert_eq!(t.get().to_bits(), y.to_bits(), "{case} {i}");
            }
        }
        assert!(flips >= 4, "{flips}");
        assert!(skipped > 10_000, "{skipped}");
    }

    #[test]
    fn signs_follow_the_protocol() {
        // Nose up: rotating about body -y raises the nose.
        let (p, r, y) = euler_angles(DQuat::from_rotation_y(-0.3));
        assert!((p - 0.3).abs() < 1e-15 && r.abs() < 1e-15 && y.abs() < 1e-15);
        // Right wing down: rotation about +x (forward) lifts the left (+y) side.
        let q = DQuat::from_rotation_x(0.2);
        assert!(q.mul_vec3(DVec3::NEG_Y).z < 0.0);
        let (_, r, _) = euler_angles(q);
        assert!((r - 0.2).abs() < 1e-15);
        // Nose left: rotation about +z turns x towards +y.
        let (_, _, y) = euler_angles(DQuat::from_rotation_z(0.4));
        assert!((y - 0.4).abs() < 1e-15);
        // Round trip.
        let (p, r, y) = euler_angles(from_euler_angles(0.7, -0.4, 2.9));
        assert!((p - 0.7).abs() < 1e-12 && (r + 0.4).abs() < 1e-12 && (y - 2.9).abs() < 1e-12);
        // A positive pitch rate raises the nose.
        let om = omega_from_rates(1.0, 0.0, 0.0);
        let (p, _, _) = euler_angles(integrate_body_rate(DQuat::IDENTITY, om, 0.1));
        assert!((p - 0.1).abs() < 1e-12);
        assert_eq!(
            rates_from_omega(omega_from_rates(1.0, 2.0, 3.0)),
            (1.0, 2.0, 3.0)
        );
    }

    #[test]
    fn angles_round_trip_and_pitch_runs_through_nose_vertical() {
        for &(p, r, y) in &[
            (0.8, 0.0, 0.0),
            (0.3, 0.5, -1.0),
            (2.0, 0.2, 0.4),
            (-2.9, -0.6, 2.5),
            (3.0, 1.2, -3.0),
        ] {
            let (p2, r2, y2) = euler_angles(from_euler_angles(p, r, y));
            assert!(
                (p2 - p).abs() < 1e-12 && (r2 - r).abs() < 1e-12 && (y2 - y).abs() < 1e-12,
                "{:?} -> {:?}",
                (p, r, y),
                (p2, r2, y2)
            );
        }
        // A pure pitch turn reads back whole, past vertical and upside down, with no roll or
        // yaw flip.
        for i in -179..=179 {
            let a = (i as f64).to_radians();
            let (p, r, y) = euler_angles(DQuat::from_rotation_y(-a));
            assert!(
                (p - a).abs() < 1e-12 && r.abs() < 1e-12 && y.abs() < 1e-12,
                "{i}"
            );
        }
        assert!((wrap_pi(3.5) - (3.5 - std::f64::consts::TAU)).abs() < 1e-15);
        assert_eq!(wrap_pi(std::f64::consts::PI), std::f64::consts::PI);
    }

    #[test]
    fn the_branch_follows_pitch_past_vertical_and_keeps_a_roll_of_100_degrees_as_roll() {
        let mut b = AttitudeBranch::default();
        for i in 0..=360 {
            let a = (i as f64).to_radians();
            let (p, r, y) = b.angles(DQuat::from_rotation_y(-a));
            assert!(
                (wrap_pi(p - a)).abs() < 1e-12 && r.abs() < 1e-12 && wrap_pi(y).abs() < 1e-12,
                "{i}: {:?}",
                (p, r, y)
            );
        }
        let mut b = AttitudeBranch::default();
        let (p, r, _) = b.angles(DQuat::from_rotation_y(-0.8) * DQuat::from_rotation_x(1.75));
        assert!((p - 0.8).abs() < 1e-12 && (r - 1.75).abs() < 1e-12);
        // Past 120 degrees the roll is read on the other branch.
        let (_, r, _) = b.angles(DQuat::from_rotation_y(-0.8) * DQuat::from_rotation_x(2.2));
        assert!((r - (2.2 - std::f64::consts::PI)).abs() < 1e-12, "{r}");
    }

    #[test]
    fn yaw_stays_continuous() {
        let mut c = ContinuousYaw::default();
        let mut last = 0.0;
        for i in 0..1000 {
            let truth = i as f64 * 0.05;
            let (_, _, raw) = euler_angles(DQuat::from_rotation_z(truth));
            last = c.update(raw);
            assert!((last - truth).abs() < 1e-9);
        }
        assert!(last > 40.0);
    }
}

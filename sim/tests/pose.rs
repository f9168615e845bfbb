//! The commanded wing poses' shortcuts give the bits of the general path: the tabulated
//! sines and cosines of the baseline angles and the left/right sharing of a symmetric pose
//! ([`sim::model::wing_frames_into`]) against [`sim::model::wing_frame`] per wing, for
//! symmetric and asymmetric poses, with touched and untouched angles.

use glam::DMat3;
use sim::kinematics::{AngleState, LEFT, RIGHT};
use sim::model::{rotations_of_trig, wing_frame, wing_frames_into, AngleTrig, WingFrame};
use sim::FlySpec;

/// Every field of a wing frame, in its bits.
fn bits(f: &WingFrame) -> Vec<u64> {
    let mut v: Vec<f64> = Vec::new();
    v.extend(f.rot.to_cols_array());
    for x in [f.omega_rel, f.omega_rel_dot, f.hinge, f.d, f.d1, f.d2] {
        v.extend(x.to_array());
    }
    v.extend(f.inertia.to_cols_array());
    v.extend(f.angles);
    v.into_iter().map(f64::to_bits).collect()
}

fn mat_bits(m: DMat3) -> [u64; 9] {
    m.to_cols_array().map(f64::to_bits)
}

#[test]
fn tabulated_rotations_are_glams_bit_for_bit() {
    let mut angles = vec![0.0, -0.0, 1e-300, -1e-300, std::f64::consts::PI, -2.5, 1e10];
    angles.extend((0..200).map(|i| -4.0 + i as f64 * 0.0437));
    for &x in &angles {
        for &y in &angles {
            let st: [AngleState; 3] = [[x, 0.1, 0.2], [y, 0.3, 0.4], [x - y, 0.5, 0.6]];
            let t = AngleTrig::of(&st);
            let [rz, ry, rx] = rotations_of_trig(&t);
            assert_eq!(
                mat_bits(rz),
                mat_bits(DMat3::from_rotation_z(x + std::f64::consts::PI))
            );
            assert_eq!(mat_bits(ry), mat_bits(DMat3::from_rotation_y(-y)));
            assert_eq!(mat_bits(rx), mat_bits(DMat3::from_rotation_x(x - y)));
        }
    }
}

#[test]
fn shortcut_wing_frames_match_the_general_path_bit_for_bit() {
    let fly = FlySpec::default().load().unwrap();
    let f = fly.kinematics.frequency_hz;
    let (mut cases, mut shared, mut kept) = (0, 0, 0);
    for i in 0..40 {
        let frac = i as f64 / 40.0;
        let base = [
            fly.kinematics.wings[RIGHT].eval(frac, f),
            fly.kinematics.wings[LEFT].eval(frac, f),
        ];
        let trig = [AngleTrig::of(&base[RIGHT]), AngleTrig::of(&base[LEFT])];
        // Commands: none, symmetric on each angle, on one wing only, opposite on the two
        // wings, and every angle at once.
        for c in 0..12 {
            let mut a = base;
            let h = 0.01 * (1 + i % 7) as f64;
            match c {
                0 => {}
                1..=3 => {
                    for w in [RIGHT, LEFT] {
                        a[w][c - 1][0] += h;
                        a[w][c - 1][1] += 3.0 * h;
                    }
                }
                4..=6 => a[RIGHT][c - 4][0] += h,
                7..=9 => {
                    a[RIGHT][c - 7][0] += h;
                    a[LEFT][c - 7][0] -= h;
                }
                10 => {
                    for w in [RIGHT, LEFT] {
                        for (k, angle) in a[w].iter_mut().enumerate() {
                            angle[0] += h * (k + 1) as f64;
                            angle[2] -= h;
                        }
                    }
                }
                _ => a[LEFT][0][2] += h,
            }
            let want = [
                wing_frame(&fly, RIGHT, &a[RIGHT]),
                wing_frame(&fly, LEFT, &a[LEFT]),
            ];
            for t in [Some(&trig), None] {
                let mut got = [WingFrame::default(); 2];
                wing_frames_into(&fly, &a, t, &mut got);
                for w in [RIGHT, LEFT] {
                    assert_eq!(
                        bits(&got[w]),
                        bits(&want[w]),
                        "point {i}, case {c}, wing {w}"
                    );
                }
                cases += 1;
            }
            let flat = |w: usize| {
                a[w].iter()
                    .flatten()
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            };
            shared += usize::from(flat(RIGHT) == flat(LEFT));
            kept += (0..3)
                .filter(|&k| a[RIGHT][k][0].to_bits() == base[RIGHT][k][0].to_bits())
                .count();
        }
    }
    // The shortcuts were taken: symmetric poses, and angles with the baseline's bits.
    assert!(
        cases == 960 && shared > 100 && kept > 500,
        "{cases} {shared} {kept}"
    );
}

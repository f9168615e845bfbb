//! Random sparse circuits, for the allocation test and the update benchmark.

use protocol::rng::Xoshiro256;

use crate::spec::{
    ActivationSpec, EdgeSpec, KindSpec, LearnSpec, Located, NodeSpec, Quantity, Spec,
};

fn at<T>(value: T) -> Located<T> {
    Located::new(value, 0)
}

/// A random circuit of `neurons` tanh neurons, each with `fan_in` incoming edges from the
/// inputs, a constant, earlier neurons and delay nodes; one delay per 20 neurons feeds a random
/// neuron's activity back (1 to 4 updates late), one edge in 50 is plastic (Hebbian, bounded),
/// and three outputs read the last neurons. Pitch, pitch rate and roll are its inputs.
pub fn random_sparse(neurons: usize, fan_in: usize, seed: u64) -> Spec {
    let mut rng = Xoshiro256::seed(seed);
    let mut nodes = Vec::new();
    let mut edges = Vec::new();
    let node = |name: String, kind: KindSpec| NodeSpec {
        name,
        line: 0,
        kind,
    };
    for (name, afferent) in [
        ("pitch", "pitch_rad"),
        ("pitch_rate", "pitch_rate_rad_s"),
        ("roll", "roll_rad"),
    ] {
        nodes.push(node(
            name.into(),
            KindSpec::Input {
                afferent: at(afferent.into()),
                unit: None,
            },
        ));
    }
    nodes.push(node(
        "bias".into(),
        KindSpec::Constant {
            value: at(Quantity::Number(0.1)),
        },
    ));
    let n_delays = (neurons / 20).max(1);
    for d in 0..n_delays {
        nodes.push(node(
            format!("d{d}"),
            KindSpec::Delay {
                steps: at(Quantity::Number((1 + rng.below(4)) as f64)),
            },
        ));
    }
    let sources_before_neurons = nodes.len();
    let mut edge = |from: String, to: String, weight: f64, learn: Option<LearnSpec>| {
        let n = edges.len();
        edges.push(EdgeSpec {
            delay_steps: None,
            name: format!("e{n}"),
            line: 0,
            from: at(from),
            to: at(to),
            weight: Some(at(Quantity::Number(weight))),
            learn,
        })
    };
    for i in 0..neurons {
        nodes.push(node(
            format!("n{i}"),
            KindSpec::Neuron {
                activation: ActivationSpec::Tanh,
            },
        ));
        for _ in 0..fan_in {
            let pool = sources_before_neurons + i;
            let j = rng.below(pool);
            let from = if j < sources_before_neurons {
                nodes[j].name.clone()
            } else {
                format!("n{}", j - sources_before_neurons)
            };
            let w = (rng.next_f64() - 0.5) * 2.0 / (fan_in as f64).sqrt();
            let learn = (rng.below(50) == 0).then(|| LearnSpec {
                line: 0,
                eta: at(Quantity::Number(1e-3)),
                pre: None,
                post: None,
                w_min: Some(at(Quantity::Number(-1.0))),
                w_max: Some(at(Quantity::Number(1.0))),
            });
            edge(from, format!("n{i}"), w, learn);
        }
    }
    for d in 0..n_delays {
        let src = rng.below(neurons);
        edge(format!("n{src}"), format!("d{d}"), 1.0, None);
    }
    for (k, mode) in [
        "stroke_offset",
        "amplitude_asymmetry",
        "wing_pitch_asymmetry",
    ]
    .into_iter()
    .enumerate()
    {
        let name = format!("out{k}");
        nodes.push(node(
            name.clone(),
            KindSpec::Output {
                mode: at(mode.into()),
                unit: None,
                activation: ActivationSpec::Linear,
            },
        ));
        let src = neurons.saturating_sub(1 + k);
        edge(format!("n{src}"), name, 0.01, None);
    }
    Spec {
        name: format!("random-{neurons}x{fan_in}-{seed}"),
        description: "random sparse circuit".into(),
        source: "<random>".into(),
        params: Vec::new(),
        nodes,
        edges,
        no_outputs: false,
    }
}

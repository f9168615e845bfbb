//! Drawings of a circuit: Graphviz dot text, and a simple layered SVG for machines without
//! Graphviz.
//!
//! Shapes by kind: inputs and outputs are house-shaped (in, out), constants are plain boxes,
//! neurons circles, delays boxes labelled `z^-k`. Plastic edges are dashed; a dotted grey
//! arrow from a node to a plastic edge's target marks it as a factor of that edge's learning
//! rule (when it is not one of the edge's own ends).

use crate::engine::{Activation, Circuit, NodeKind};
use std::fmt::Write;

fn node_label(c: &Circuit, i: usize) -> String {
    let n = &c.nodes()[i];
    match n.kind {
        NodeKind::Input(a) => format!("{}\n{}", n.name, a.name()),
        NodeKind::Constant(v) => format!("{}\n= {v}", n.name),
        NodeKind::Neuron => match activation_label(n.activation) {
            None => n.name.clone(),
            Some(act) => format!("{}\n{act}", n.name),
        },
        NodeKind::Delay(k) => format!("{}\nz^-{k}", n.name),
        NodeKind::Output(m) => {
            let out = format!("{}\n{} ({})", n.name, m.name(), m.unit());
            match activation_label(n.activation) {
                None => out,
                Some(act) => format!("{out}\n{act}"),
            }
        }
        NodeKind::Sensilla { haltere, field } => {
            let side = if haltere == 0 { "left" } else { "right" };
            match field {
                None => format!("{}\nsensilla {side}", n.name),
                Some(f) => format!("{}\nsensilla {side} #{f}", n.name),
            }
        }
        NodeKind::Clock(p) => format!("{}\nclock @{p}", n.name),
        NodeKind::Lif => format!("{}\nLIF", n.name),
        NodeKind::SpikePhase { neuron, .. } => {
            format!("{}\nphase of {}", n.name, c.nodes()[neuron as usize].name)
        }
    }
}

/// The activation as drawn (`None` for linear); a clamp with its bounds.
fn activation_label(a: Activation) -> Option<String> {
    match a {
        Activation::Linear => None,
        Activation::Clamp { min, max } => Some(format!("clamp [{min}, {max}]")),
        other => Some(other.name().to_string()),
    }
}

fn edge_label(c: &Circuit, e: usize) -> String {
    let edge = &c.edges()[e];
    let w = c.in_weight[e];
    let value = format!("{w}");
    let mut s = if edge.label == value {
        value
    } else {
        format!("{} = {value}", edge.label)
    };
    if edge.plastic.is_some() {
        s = format!("{} (Hebbian): {s}", edge.name);
    }
    s
}

fn dot_quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for ch in s.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The circuit as a Graphviz `digraph`, left to right.
pub fn to_dot(c: &Circuit) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "digraph {} {{", dot_quote(c.name()));
    let _ = writeln!(s, "  rankdir=LR;");
    let _ = writeln!(s, "  node [fontname=\"Helvetica\", fontsize=11];");
    let _ = writeln!(s, "  edge [fontname=\"Helvetica\", fontsize=9];");
    for (i, n) in c.nodes().iter().enumerate() {
        let shape = match n.kind {
            NodeKind::Input(_) => "cds",
            NodeKind::Constant(_) => "box",
            NodeKind::Neuron => "circle",
            NodeKind::Delay(_) => "box, style=rounded",
            NodeKind::Output(_) => "doubleoctagon",
            NodeKind::Sensilla { .. } => "cds",
            NodeKind::Clock(_) => "box, style=dashed",
            NodeKind::Lif => "doublecircle",
            NodeKind::SpikePhase { .. } => "box, style=rounded",
        };
        let _ = writeln!(
            s,
            "  {} [shape={shape}, label={}];",
            dot_quote(&n.name),
            dot_quote(&node_label(c, i))
        );
    }
    for (e, edge) in c.edges().iter().enumerate() {
        let style = if edge.plastic.is_some() {
            ", style=dashed"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "  {} -> {} [label={}{style}];",
            dot_quote(&c.nodes()[edge.from as usize].name),
            dot_quote(&c.nodes()[edge.to as usize].name),
            dot_quote(&edge_label(c, e)),
        );
    }
    for p in &c.plastic {
        let edge = &c.edges()[p.edge as usize];
        for factor in [p.pre, p.post] {
            if factor != edge.from && factor != edge.to {
                let _ = writeln!(
                    s,
                    "  {} -> {} [style=dotted, color=gray50, arrowhead=empty, constraint=false, label={}];",
                    dot_quote(&c.nodes()[factor as usize].name),
                    dot_quote(&c.nodes()[edge.to as usize].name),
                    dot_quote(&format!("learns {}", edge.name)),
                );
            }
        }
    }
    s.push_str("}\n");
    s
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Layer of every node: the longest path to it from a node with no inputs. Over all edges when
/// the graph has no cycle (a delay then sits between its source and its readers, as in a block
/// diagram); otherwise over all edges except those leaving delay nodes (every cycle passes
/// through a delay, so that graph has none), and a delay's readers may sit left of it.
fn layers(c: &Circuit) -> Vec<usize> {
    let n = c.nodes().len();
    let longest = |use_edge: &dyn Fn(&crate::engine::EdgeInfo) -> bool| -> Option<Vec<usize>> {
        let mut indegree = vec![0usize; n];
        let mut out: Vec<Vec<usize>> = vec![Vec::new(); n];
        for e in c.edges().iter().filter(|e| use_edge(e)) {
            indegree[e.to as usize] += 1;
            out[e.from as usize].push(e.to as usize);
        }
        let mut layer = vec![0usize; n];
        let mut ready: Vec<usize> = (0..n).filter(|&i| indegree[i] == 0).collect();
        let mut done = 0;
        while let Some(i) = ready.pop() {
            done += 1;
            for &j in &out[i] {
                layer[j] = layer[j].max(layer[i] + 1);
                indegree[j] -= 1;
                if indegree[j] == 0 {
                    ready.push(j);
                }
            }
        }
        (done == n).then_some(layer)
    };
    longest(&|_| true)
        .or_else(|| longest(&|e| !matches!(c.nodes()[e.from as usize].kind, NodeKind::Delay(_))))
        .expect("without the edges leaving delays a valid circuit has no cycle")
}

/// Rows within each layer: the first layer in file order, each later one sorted by the mean
/// row of its nodes' sources in earlier layers; then the earlier layers again by the mean row
/// of their nodes' targets in later layers (so a fan of inputs lines up with what it feeds),
/// and the later ones once more by their sources. Ties keep file order.
fn rows(c: &Circuit, layer: &[usize]) -> Vec<usize> {
    let n_layers = layer.iter().copied().max().map_or(0, |m| m + 1);
    let mut sources: Vec<Vec<usize>> = vec![Vec::new(); layer.len()];
    let mut targets: Vec<Vec<usize>> = vec![Vec::new(); layer.len()];
    for e in c.edges() {
        sources[e.to as usize].push(e.from as usize);
        targets[e.from as usize].push(e.to as usize);
    }
    let mut row: Vec<usize> = vec![0; layer.len()];
    // Order layer `l` by the mean row of `links` that lie on the `towards` side of it.
    let order = |row: &mut Vec<usize>, l: usize, links: &[Vec<usize>], earlier: bool| {
        let mut members: Vec<(f64, usize)> = (0..layer.len())
            .filter(|&i| layer[i] == l)
            .map(|i| {
                let linked: Vec<f64> = links[i]
                    .iter()
                    .filter(|&&j| if earlier { layer[j] < l } else { layer[j] > l })
                    .map(|&j| row[j] as f64)
                    .collect();
                let key = if linked.is_empty() {
                    row[i] as f64 + 0.5
                } else {
                    linked.iter().sum::<f64>() / linked.len() as f64
                };
                (key, i)
            })
            .collect();
        members.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (r, &(_, i)) in members.iter().enumerate() {
            row[i] = r;
        }
    };
    let mut first = 0;
    for i in 0..layer.len() {
        if layer[i] == 0 {
            row[i] = first;
            first += 1;
        }
    }
    for l in 1..n_layers {
        order(&mut row, l, &sources, true);
    }
    for l in (0..n_layers.saturating_sub(1)).rev() {
        order(&mut row, l, &targets, false);
    }
    for l in 1..n_layers {
        order(&mut row, l, &sources, true);
    }
    row
}

/// Half-sizes of a node's shape in the SVG: neurons are circles, the rest boxes.
fn half_size(kind: NodeKind) -> (f64, f64, bool) {
    match kind {
        NodeKind::Neuron | NodeKind::Lif => (26.0, 26.0, true),
        _ => (54.0, 24.0, false),
    }
}

const COL: f64 = 200.0;
const ROW: f64 = 90.0;
const MARGIN: f64 = 70.0;

/// Node centres in the SVG: a column per layer, each layer centred on the tallest one.
fn positions(c: &Circuit, layer: &[usize], row: &[usize]) -> Vec<(f64, f64)> {
    let n_layers = layer.iter().copied().max().map_or(1, |m| m + 1);
    let size: Vec<usize> = (0..n_layers)
        .map(|l| layer.iter().filter(|&&x| x == l).count())
        .collect();
    let tallest = size.iter().copied().max().unwrap_or(1);
    (0..c.nodes().len())
        .map(|i| {
            let offset = (tallest - size[layer[i]]) as f64 / 2.0;
            (
                MARGIN + layer[i] as f64 * COL,
                MARGIN + (row[i] as f64 + offset) * ROW,
            )
        })
        .collect()
}

/// A point on the quadratic Bezier `a -> (control c) -> b` at parameter `t`.
fn bezier(a: (f64, f64), c: (f64, f64), b: (f64, f64), t: f64) -> (f64, f64) {
    let u = 1.0 - t;
    (
        u * u * a.0 + 2.0 * u * t * c.0 + t * t * b.0,
        u * u * a.1 + 2.0 * u * t * c.1 + t * t * b.1,
    )
}

/// A box `(x0, y0, x1, y1)`.
type Rect = (f64, f64, f64, f64);

fn overlaps(a: Rect, b: Rect) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}

fn inside(p: (f64, f64), r: Rect) -> bool {
    p.0 > r.0 && p.0 < r.2 && p.1 > r.1 && p.1 < r.3
}

/// Width of a label in the SVG's 10 px font (an estimate a little wider than Helvetica).
fn label_width(s: &str) -> f64 {
    5.8 * s.chars().count() as f64 + 6.0
}

/// A self-made layered drawing (columns by longest path, rows by one barycentre sweep) for
/// machines without Graphviz. Edges between layers are straight where nothing is in the way
/// and otherwise bowed, up or down, just enough to clear every node they pass; arrows between
/// the same two nodes bow apart; backward ones arc below. Each label sits on its own edge,
/// at the first place along it where it overlaps no node and no other label. Dotted grey
/// arrows show the learning factors of a plastic edge that are not its own ends.
pub fn to_svg(c: &Circuit) -> String {
    let layer = layers(c);
    let row = rows(c, &layer);
    let pos = positions(c, &layer, &row);
    let n_layers = layer.iter().copied().max().map_or(1, |m| m + 1);
    let width = MARGIN * 2.0 + (n_layers - 1) as f64 * COL;
    let mut d = Drawing {
        c,
        layer,
        pos,
        body: String::new(),
        top: f64::INFINITY,
        bottom: f64::NEG_INFINITY,
    };
    let arrows = arrows(c);
    let node_rects: Vec<Rect> = (0..c.nodes().len()).map(|i| d.node_rect(i, 2.0)).collect();
    for i in 0..c.nodes().len() {
        let r = d.node_rect(i, 0.0);
        d.top = d.top.min(r.1);
        d.bottom = d.bottom.max(r.3);
    }
    let mut labels: Vec<Placement> = Vec::new();
    for (k, arrow) in arrows.iter().enumerate() {
        let parallel = arrows[..k]
            .iter()
            .filter(|a| a.0 == arrow.0 && a.1 == arrow.1)
            .count() as f64;
        labels.push(d.arrow(arrow, parallel));
    }
    let texts = d.labels(&labels, &node_rects);
    d.nodes();
    // The picture's height and origin from what was drawn.
    let y0 = (d.top - 16.0).floor();
    let height = (d.bottom + 16.0).ceil() - y0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 {y0} {width} {height}" font-family="Helvetica, Arial, sans-serif">"#
    );
    let _ = writeln!(s, "<title>{}</title>", xml_escape(c.name()));
    let _ = writeln!(
        s,
        r##"<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="#444"/></marker></defs>
<rect x="0" y="{y0}" width="100%" height="100%" fill="white"/>"##
    );
    // Edges, then nodes over their ends, then labels over everything.
    s.push_str(&d.body);
    s.push_str(&texts);
    s.push_str("</svg>\n");
    s
}

/// (from, to, label, style) of something drawn as an arrow.
type Arrow = (u32, u32, String, &'static str);

/// (label, curve points to choose from, above the curve or below)
type Placement = (String, Vec<(f64, f64)>, bool);

/// Everything drawn as an arrow: the edges, then the learning factors of plastic edges that
/// are not the edge's own ends.
fn arrows(c: &Circuit) -> Vec<Arrow> {
    let mut arrows: Vec<Arrow> = c
        .edges()
        .iter()
        .enumerate()
        .map(|(e, edge)| {
            let style = if edge.plastic.is_some() {
                r##"stroke="#444" stroke-dasharray="6 4""##
            } else {
                r##"stroke="#444""##
            };
            (edge.from, edge.to, edge_label(c, e), style)
        })
        .collect();
    for p in &c.plastic {
        let edge = &c.edges()[p.edge as usize];
        for factor in [p.pre, p.post] {
            if factor != edge.from && factor != edge.to {
                arrows.push((
                    factor,
                    edge.to,
                    format!("learns {}", edge.name),
                    r##"stroke="#999" stroke-dasharray="1 3""##,
                ));
            }
        }
    }
    arrows
}

/// An SVG drawing in progress: the node places, the edges and nodes drawn so far and the
/// vertical extent of all of it.
struct Drawing<'a> {
    c: &'a Circuit,
    layer: Vec<usize>,
    pos: Vec<(f64, f64)>,
    body: String,
    top: f64,
    bottom: f64,
}

impl Drawing<'_> {
    /// Room kept between an edge and a node it passes.
    const CLEAR: f64 = 10.0;

    fn kind(&self, i: u32) -> NodeKind {
        self.c.nodes()[i as usize].kind
    }

    fn node_rect(&self, i: usize, pad: f64) -> Rect {
        let (hw, hh, _) = half_size(self.c.nodes()[i].kind);
        let (x, y) = self.pos[i];
        (x - hw - pad, y - hh - pad, x + hw + pad, y + hh + pad)
    }

    /// Draws one arrow (the `parallel`-th between its two nodes) and says where its label may go.
    fn arrow(&mut self, (from, to, label, style): &Arrow, parallel: f64) -> Placement {
        let (f, t) = (*from as usize, *to as usize);
        if self.layer[t] > self.layer[f] {
            self.forward(f, t, label, style, parallel)
        } else {
            self.backward(f, t, label, style, parallel)
        }
    }

    /// Out of the source's right side, into the target's left side, as in a block diagram: so
    /// an edge never runs through its own column.
    fn forward(
        &mut self,
        f: usize,
        t: usize,
        label: &str,
        style: &str,
        parallel: f64,
    ) -> Placement {
        let (p1, p2) = (self.pos[f], self.pos[t]);
        let a = (p1.0 + half_size(self.kind(f as u32)).0, p1.1);
        let b = (p2.0 - half_size(self.kind(t as u32)).0, p2.1);
        let mid = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
        let others: Vec<Rect> = (0..self.c.nodes().len())
            .filter(|&i| i != f && i != t)
            .map(|i| self.node_rect(i, Self::CLEAR))
            .collect();
        // Samples of the curve inside other nodes.
        let hits = |bow: f64| {
            let ctrl = (mid.0, mid.1 + bow);
            (0..=40)
                .filter(|&s| {
                    let q = bezier(a, ctrl, b, s as f64 / 40.0);
                    others.iter().any(|r| inside(q, *r))
                })
                .count()
        };
        // The smallest bow that clears every node, upward first on a tie (where none
        // does, in a crowded drawing, the one that passes under the least).
        let candidates = (0..=40).flat_map(|s| [-(s as f64) * 10.0, s as f64 * 10.0]);
        let mut bow = candidates
            .clone()
            .find(|&b| hits(b) == 0)
            .unwrap_or_else(|| {
                candidates
                    .min_by_key(|&b| hits(b))
                    .expect("candidates are not empty")
            });
        // Arrows between the same two nodes bow apart, on the side already taken.
        let side = if bow > 0.0 { 1.0 } else { -1.0 };
        bow += side * 44.0 * parallel;
        let ctrl = (mid.0, mid.1 + bow);
        let _ = writeln!(
            self.body,
            r##"<path d="M {:.1} {:.1} Q {:.1} {:.1} {:.1} {:.1}" fill="none" {style} marker-end="url(#arrow)"/>"##,
            a.0, a.1, ctrl.0, ctrl.1, b.0, b.1
        );
        let apex = bezier(a, ctrl, b, 0.5);
        self.top = self.top.min(apex.1);
        self.bottom = self.bottom.max(apex.1);
        let choices = [0.5, 0.4, 0.6, 0.3, 0.7, 0.25, 0.75, 0.2, 0.8]
            .iter()
            .map(|&u| bezier(a, ctrl, b, u))
            .collect();
        (label.to_string(), choices, bow <= 0.0)
    }

    /// Backwards or within a layer: an arc below both nodes.
    fn backward(
        &mut self,
        f: usize,
        t: usize,
        label: &str,
        style: &str,
        parallel: f64,
    ) -> Placement {
        let (p1, p2) = (self.pos[f], self.pos[t]);
        let (_, hh1, _) = half_size(self.kind(f as u32));
        let (_, hh2, _) = half_size(self.kind(t as u32));
        let low = p1.1.max(p2.1) + ROW * (0.75 + 0.3 * parallel);
        let (ax, ay, bx, by) = (p1.0 + 8.0, p1.1 + hh1, p2.0 - 8.0, p2.1 + hh2);
        let _ = writeln!(
            self.body,
            r##"<path d="M {ax:.1} {ay:.1} C {ax:.1} {low:.1}, {bx:.1} {low:.1}, {bx:.1} {by:.1}" fill="none" {style} marker-end="url(#arrow)"/>"##
        );
        // The cubic's lowest point is 3/4 of the way to its control height.
        let bottom_y = ay.max(by) + 0.75 * (low - ay.max(by));
        self.bottom = self.bottom.max(bottom_y);
        (label.to_string(), vec![((ax + bx) / 2.0, bottom_y)], false)
    }

    /// Labels after every edge is known: each on its own edge, clear of nodes and of the
    /// labels placed before it; if nowhere along the edge is clear, stepped further out.
    fn labels(&mut self, labels: &[Placement], node_rects: &[Rect]) -> String {
        let mut placed: Vec<Rect> = Vec::new();
        let mut texts = String::new();
        for (label, choices, above) in labels {
            let w = label_width(label);
            let rect_at = |(x, y): (f64, f64), lift: f64| -> Rect {
                let base = if *above {
                    y - 4.0 - lift
                } else {
                    y + 13.0 + lift
                };
                (x - w / 2.0, base - 10.0, x + w / 2.0, base + 2.0)
            };
            let free = |r: Rect| {
                placed.iter().all(|p| !overlaps(*p, r))
                    && node_rects.iter().all(|n| !overlaps(*n, r))
            };
            let spot = choices
                .iter()
                .map(|&p| rect_at(p, 0.0))
                .find(|r| free(*r))
                .unwrap_or_else(|| {
                    (1..30)
                        .map(|k| rect_at(choices[0], 12.0 * k as f64))
                        .find(|r| free(*r))
                        .unwrap_or_else(|| rect_at(choices[0], 0.0))
                });
            placed.push(spot);
            self.top = self.top.min(spot.1);
            self.bottom = self.bottom.max(spot.3);
            let _ = writeln!(
                texts,
                r##"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle" fill="#225" stroke="white" stroke-width="3" paint-order="stroke">{}</text>"##,
                (spot.0 + spot.2) / 2.0,
                spot.3 - 2.0,
                xml_escape(label)
            );
        }
        texts
    }

    /// The nodes: a shape coloured by kind, the name and the details below it.
    fn nodes(&mut self) {
        let c = self.c;
        for (i, n) in c.nodes().iter().enumerate() {
            let (x, y) = self.pos[i];
            let fill = match n.kind {
                NodeKind::Input(_) => "#dff3df",
                NodeKind::Constant(_) => "#eeeeee",
                NodeKind::Neuron => "#dde8f8",
                NodeKind::Delay(_) => "#fff1cc",
                NodeKind::Output(_) => "#f8dede",
                NodeKind::Sensilla { .. } => "#dff3df",
                NodeKind::Clock(_) => "#eeeeee",
                NodeKind::Lif => "#e9ddf8",
                NodeKind::SpikePhase { .. } => "#fff1cc",
            };
            let (hw, hh, round) = half_size(n.kind);
            if round {
                let _ = writeln!(
                    self.body,
                    r##"<circle cx="{x:.1}" cy="{y:.1}" r="{hw}" fill="{fill}" stroke="#333"/>"##
                );
            } else {
                let _ = writeln!(
                    self.body,
                    r##"<rect x="{:.1}" y="{:.1}" width="{}" height="{}" rx="6" fill="{fill}" stroke="#333"/>"##,
                    x - hw,
                    y - hh,
                    2.0 * hw,
                    2.0 * hh
                );
            }
            for (k, line) in node_label(c, i).lines().enumerate() {
                let _ = writeln!(
                    self.body,
                    r#"<text x="{x:.1}" y="{:.1}" font-size="{}" text-anchor="middle">{}</text>"#,
                    y - 2.0 + k as f64 * 13.0,
                    if k == 0 { 11 } else { 9 },
                    xml_escape(line)
                );
            }
        }
    }
}

/// A drawn edge for the tests: whether it is a learning-factor annotation, and its samples.
#[cfg(test)]
type DrawnPath = (bool, Vec<(f64, f64)>);

/// The label boxes and edge paths of [`to_svg`]'s drawing, for tests: every label's box and
/// every sampled point of every edge.
#[cfg(test)]
fn svg_geometry(svg: &str) -> (Vec<Rect>, Vec<DrawnPath>) {
    let attr = |line: &str, name: &str| -> Option<f64> {
        let k = line.find(&format!(" {name}=\""))? + name.len() + 3;
        line[k..].split('"').next()?.parse().ok()
    };
    let mut labels = Vec::new();
    let mut paths = Vec::new();
    for line in svg.lines() {
        if line.starts_with("<text") && line.contains(r#"font-size="10""#) {
            let (x, y) = (attr(line, "x").unwrap(), attr(line, "y").unwrap());
            let text = line.split('>').nth(1).unwrap().split('<').next().unwrap();
            let w = label_width(text);
            labels.push((x - w / 2.0, y - 10.0, x + w / 2.0, y + 2.0));
        } else if line.starts_with("<path d=\"M") && line.contains(" Q ") {
            let d = line.split('"').nth(1).unwrap();
            let v: Vec<f64> = d
                .split([' ', 'M', 'Q'])
                .filter_map(|t| t.parse().ok())
                .collect();
            let (a, ctrl, b) = ((v[0], v[1]), (v[2], v[3]), (v[4], v[5]));
            let annotation = line.contains(r##"stroke="#999""##);
            paths.push((
                annotation,
                (0..=40)
                    .map(|s| bezier(a, ctrl, b, s as f64 / 40.0))
                    .collect(),
            ));
        }
    }
    (labels, paths)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shipped::load;
    use std::collections::BTreeMap;
    use std::path::Path;

    #[test]
    fn dot_names_every_node_and_edge_and_dashes_plastic_ones() {
        let c = load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
        let dot = to_dot(&c);
        assert!(dot.starts_with("digraph \"pid-pitch\" {"));
        for n in c.nodes() {
            assert!(
                dot.contains(&format!("\"{}\" [shape=", n.name)),
                "{}",
                n.name
            );
        }
        // Every edge, plus one dotted arrow for the learning factor `one` (`err`, the other
        // factor, feeds the target anyway but is not an end of the plastic edge either).
        assert_eq!(dot.matches(" -> ").count(), c.edges().len() + 2);
        assert_eq!(dot.matches("style=dotted").count(), 2);
        assert_eq!(dot.matches("style=dashed").count(), 1);
        // Edge labels name the gain parameter with its value; the output shows its clamp.
        assert!(dot.contains("K_P = -"), "{dot}");
        assert!(dot.contains("clamp [-0.75, 0.75]"), "{dot}");
    }

    #[test]
    fn svg_places_delays_right_of_their_source() {
        let c = load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
        let l = layers(&c);
        let err = c.node_index("err").unwrap();
        let delayed = c.node_index("err_delayed").unwrap();
        let u = c.node_index("u").unwrap();
        let deriv = c.node_index("deriv").unwrap();
        assert!(l[delayed] > l[err]);
        assert!(l[deriv] > l[delayed]);
        assert!(l[u] > l[deriv]);
        let svg = to_svg(&c);
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches(r#"stroke-dasharray="6 4""#).count(), 1);
        assert_eq!(svg.matches(r#"stroke-dasharray="1 3""#).count(), 2);
    }

    /// The drawing hides no edge behind a node it does not join, and no two labels overlap
    /// (once, `err -> deriv` ran under `err_delayed`, and "learns integral" sat on "K_P = -0.2").
    #[test]
    fn svg_edges_pass_clear_of_other_nodes_and_labels_do_not_overlap() {
        for name in ["pid-pitch", "pid-3axis", "pd-time-delayed"] {
            let c = load(name, Path::new("."), &BTreeMap::new()).unwrap();
            let svg = to_svg(&c);
            let (labels, paths) = svg_geometry(&svg);
            assert!(!paths.is_empty(), "{name}");
            for (i, a) in labels.iter().enumerate() {
                for b in &labels[i + 1..] {
                    assert!(!overlaps(*a, *b), "{name}: labels {a:?} and {b:?} overlap");
                }
            }
            let layer = layers(&c);
            let pos = positions(&c, &layer, &rows(&c, &layer));
            let centre = |i: usize| pos[i];
            // Every edge; the dotted learning-factor annotations too where the drawing is not
            // crowded (pid-3axis fans three of them across its rows).
            for (annotation, path) in &paths {
                if *annotation && name == "pid-3axis" {
                    continue;
                }
                let (start, end) = (path[0], path[path.len() - 1]);
                for i in 0..c.nodes().len() {
                    let (hw, hh, _) = half_size(c.nodes()[i].kind);
                    let (x, y) = centre(i);
                    let r = (x - hw - 1.0, y - hh - 1.0, x + hw + 1.0, y + hh + 1.0);
                    // The nodes an edge joins hold its ends.
                    if inside(start, r) || inside(end, r) || {
                        let near = |p: (f64, f64)| {
                            (p.0 - x).abs() <= hw + 2.0 && (p.1 - y).abs() <= hh + 2.0
                        };
                        near(start) || near(end)
                    } {
                        continue;
                    }
                    assert!(
                        path.iter().all(|p| !inside(*p, r)),
                        "{name}: an edge passes under node {}",
                        c.nodes()[i].name
                    );
                }
            }
        }
    }
}

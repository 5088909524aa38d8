//! Reverse-mode automatic differentiation on an index-based tape.
//!
//! A [`Tape`] is a `Vec` of nodes; each node holds its value and the [`Op`] that produced it
//! from earlier nodes, so creation order is already a topological order. [`Tape::backward`]
//! walks the nodes once in reverse with one exhaustive `match` over the closed [`Op`] enum and
//! returns a separate [`Grads`] store keyed by [`Var`].
//!
//! [`Tape::backward_with_seed`] starts the sweep from a non-scalar node with a given output
//! gradient. It is the equivalent of `torch.autograd.backward([r], [g])`, which is how
//! maximum-entropy IRL injects `E[SVF] − SVF_demo` at the reward map (Wulfmeier et al. 2015;
//! the paper's Alg. 1).
//!
//! Primitives: element-wise add/sub/mul, per-channel add/mul, scalar multiply, ReLU, dilated
//! conv2d (with optional bias, padding and ReLU fused in for speed — see [`conv`]), zero and
//! reflection padding, channel concat and slice, sum, and a fused log-softmax over channels
//! (fused for numerical stability). Mean and the losses are compositions.

pub mod conv;
pub mod gradcheck;
pub mod pad;
pub mod winograd;

use crate::error::{Error, Result};
use crate::tensor::{Float, Tensor};
pub use conv::Conv2dParams;
pub use pad::PadMode;
use std::fmt;
pub use winograd::WinogradTile;

/// A handle to a node on a [`Tape`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(usize);

impl Var {
    /// The node's position on the tape.
    pub fn index(self) -> usize {
        self.0
    }

    /// The handle of the node at a position of a tape listing.
    pub fn from_index(i: usize) -> Var {
        Var(i)
    }
}

/// The closed set of operations a node can come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    /// Data: no gradient flows into it.
    Input,
    /// A parameter: a leaf whose gradient is wanted.
    Param,
    /// `a + b`, same shapes.
    Add(Var, Var),
    /// `a − b`, same shapes.
    Sub(Var, Var),
    /// `a ⊙ b`, same shapes.
    Mul(Var, Var),
    /// `x[n, c, h, w] + b[c]`.
    AddChannel(Var, Var),
    /// `x[n, c, h, w] · s[c]`.
    MulChannel(Var, Var),
    /// `α · x` for a constant `α`.
    Scale(Var, f64),
    /// `max(x, 0)`.
    Relu(Var),
    /// Dilated convolution of input and weight, with an optional bias and the padding and
    /// activation given in its parameters.
    Conv2d(Var, Var, Option<Var>, Conv2dParams),
    /// Spatial padding by `pad` cells on every side.
    Pad(Var, usize, PadMode),
    /// Concatenation along channels.
    Concat(Vec<Var>),
    /// Channels `start .. start + len`.
    SliceChannels(Var, usize, usize),
    /// Sum of all elements (a scalar).
    Sum(Var),
    /// `log softmax` over the channel axis of an NCHW tensor.
    LogSoftmaxChannels(Var),
}

impl Op {
    /// Printable name of the op.
    pub fn name(&self) -> &'static str {
        match self {
            Op::Input => "input",
            Op::Param => "param",
            Op::Add(..) => "add",
            Op::Sub(..) => "sub",
            Op::Mul(..) => "mul",
            Op::AddChannel(..) => "add_channel",
            Op::MulChannel(..) => "mul_channel",
            Op::Scale(..) => "scale",
            Op::Relu(..) => "relu",
            Op::Conv2d(..) => "conv2d",
            Op::Pad(_, _, PadMode::Zero) => "zero_pad",
            Op::Pad(_, _, PadMode::Reflect) => "reflect_pad",
            Op::Concat(..) => "concat",
            Op::SliceChannels(..) => "slice_channels",
            Op::Sum(..) => "sum",
            Op::LogSoftmaxChannels(..) => "log_softmax_channels",
        }
    }

    /// The nodes this op reads.
    pub fn inputs(&self) -> Vec<Var> {
        match self {
            Op::Input | Op::Param => vec![],
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::AddChannel(a, b) | Op::MulChannel(a, b) => vec![*a, *b],
            Op::Conv2d(x, w, b, _) => [Some(*x), Some(*w), *b].into_iter().flatten().collect(),
            Op::Scale(a, _)
            | Op::Relu(a)
            | Op::Pad(a, _, _)
            | Op::SliceChannels(a, _, _)
            | Op::Sum(a)
            | Op::LogSoftmaxChannels(a) => vec![*a],
            Op::Concat(vs) => vs.clone(),
        }
    }
}

/// A deliberately wrong backward rule, for proving that gradient checks can fail.
///
/// While a fault is set, every gradient that nodes of op `op` (by [`Op::name`]) pass to their
/// inputs is multiplied by `factor`.
#[derive(Clone, Debug, PartialEq)]
pub struct Fault {
    /// The op whose backward rule is broken.
    pub op: String,
    /// What its input gradients are multiplied by.
    pub factor: f64,
}

struct Node<T: Float> {
    op: Op,
    value: Tensor<T>,
    label: String,
    requires_grad: bool,
}

/// The tape: every value computed in a forward pass, with how it was computed.
pub struct Tape<T: Float = f32> {
    nodes: Vec<Node<T>>,
    fault: Option<Fault>,
}

impl<T: Float> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// Gradients of one backward sweep, keyed by node.
pub struct Grads<T: Float> {
    grads: Vec<Option<Tensor<T>>>,
}

impl<T: Float> Grads<T> {
    /// The gradient reaching `v`, if any flowed there.
    pub fn get(&self, v: Var) -> Option<&Tensor<T>> {
        self.grads.get(v.0).and_then(|g| g.as_ref())
    }

    /// Removes and returns the gradient of `v`.
    pub fn take(&mut self, v: Var) -> Option<Tensor<T>> {
        self.grads.get_mut(v.0).and_then(|g| g.take())
    }
}

/// One line of a tape listing.
#[derive(Clone, Debug, serde::Serialize)]
pub struct NodeInfo {
    /// Position on the tape.
    pub id: usize,
    /// Op name.
    pub op: &'static str,
    /// Label given at creation (parameter names, layer names), possibly empty.
    pub label: String,
    /// Input node ids.
    pub inputs: Vec<usize>,
    /// Output shape.
    pub shape: Vec<usize>,
    /// Norm of the node's value.
    pub value_norm: f64,
    /// Norm of the gradient reaching the node, when a backward sweep is given.
    pub grad_norm: Option<f64>,
}

impl fmt::Display for NodeInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let inputs: Vec<String> = self.inputs.iter().map(|i| format!("%{i}")).collect();
        write!(
            f,
            "%{:<4} {:<21} {:<26} {:<18} |x|={:<11.5e}",
            self.id,
            self.op,
            inputs.join(","),
            format!("{:?}", self.shape),
            self.value_norm
        )?;
        if let Some(g) = self.grad_norm {
            write!(f, " |dL/dx|={g:.5e}")?;
        }
        if !self.label.is_empty() {
            write!(f, "  {}", self.label)?;
        }
        Ok(())
    }
}

impl<T: Float> Tape<T> {
    /// An empty tape.
    pub fn new() -> Self {
        Tape { nodes: Vec::new(), fault: None }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tape is empty.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Breaks (or with `None` repairs) one backward rule; see [`Fault`].
    pub fn set_fault(&mut self, fault: Option<Fault>) {
        self.fault = fault;
    }

    /// The value of a node.
    pub fn value(&self, v: Var) -> &Tensor<T> {
        &self.nodes[v.0].value
    }

    /// The op of a node.
    pub fn op(&self, v: Var) -> &Op {
        &self.nodes[v.0].op
    }

    /// Attaches a label (shown in listings) to a node.
    pub fn set_label(&mut self, v: Var, label: impl Into<String>) {
        self.nodes[v.0].label = label.into();
    }

    fn push(&mut self, op: Op, value: Tensor<T>) -> Var {
        let requires_grad = match &op {
            Op::Input => false,
            Op::Param => true,
            other => other.inputs().iter().any(|v| self.nodes[v.0].requires_grad),
        };
        self.nodes.push(Node { op, value, label: String::new(), requires_grad });
        Var(self.nodes.len() - 1)
    }

    /// Records data that needs no gradient.
    pub fn input(&mut self, value: Tensor<T>) -> Var {
        self.push(Op::Input, value)
    }

    /// Records a parameter (a leaf whose gradient is wanted) under a name.
    pub fn param(&mut self, value: Tensor<T>, name: &str) -> Var {
        let v = self.push(Op::Param, value);
        self.set_label(v, name);
        v
    }

    fn zip_with(&mut self, op: Op, a: Var, b: Var, f: impl Fn(T, T) -> T) -> Result<Var> {
        let value = self.value(a).zip_map(self.value(b), op.name(), f)?;
        Ok(self.push(op, value))
    }

    /// `a + b`.
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.zip_with(Op::Add(a, b), a, b, |x, y| x + y)
    }

    /// `a − b`.
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.zip_with(Op::Sub(a, b), a, b, |x, y| x - y)
    }

    /// `a ⊙ b`.
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.zip_with(Op::Mul(a, b), a, b, |x, y| x * y)
    }

    fn per_channel(&mut self, op: Op, x: Var, b: Var, f: impl Fn(T, T) -> T) -> Result<Var> {
        let value = self.value(x).map_channels(self.value(b), op.name(), f)?;
        Ok(self.push(op, value))
    }

    /// `x[n, c, h, w] + b[c]` (a bias).
    pub fn add_channel(&mut self, x: Var, b: Var) -> Result<Var> {
        self.per_channel(Op::AddChannel(x, b), x, b, |v, s| v + s)
    }

    /// `x[n, c, h, w] · s[c]` (a per-channel gain or mask).
    pub fn mul_channel(&mut self, x: Var, s: Var) -> Result<Var> {
        self.per_channel(Op::MulChannel(x, s), x, s, |v, g| v * g)
    }

    /// `α · x`.
    pub fn scale(&mut self, x: Var, alpha: f64) -> Var {
        let a = T::from_f64(alpha);
        let value = self.value(x).map(|v| v * a);
        self.push(Op::Scale(x, alpha), value)
    }

    /// `max(x, 0)`.
    pub fn relu(&mut self, x: Var) -> Var {
        let value = self.value(x).map(|v| if v <= T::ZERO { T::ZERO } else { v });
        self.push(Op::Relu(x), value)
    }

    /// Dilated convolution of `x` (`[N, Cin, H, W]`) with `w` (`[Cout, Cin, k, k]`) and an
    /// optional bias `b` (`[Cout]`); padding and ReLU as `p` says.
    pub fn conv2d(&mut self, x: Var, w: Var, b: Option<Var>, p: Conv2dParams) -> Result<Var> {
        let value = conv::forward(self.value(x), self.value(w), b.map(|b| self.value(b)), p)?;
        Ok(self.push(Op::Conv2d(x, w, b, p), value))
    }

    /// Pads `x` spatially by `pad` cells on each side.
    pub fn pad(&mut self, x: Var, pad: usize, mode: PadMode) -> Result<Var> {
        let value = pad::forward(self.value(x), pad, mode)?;
        Ok(self.push(Op::Pad(x, pad, mode), value))
    }

    /// Concatenates NCHW tensors along channels.
    pub fn concat(&mut self, xs: &[Var]) -> Result<Var> {
        let values: Vec<&Tensor<T>> = xs.iter().map(|&v| self.value(v)).collect();
        let value = Tensor::concat_channels(&values)?;
        Ok(self.push(Op::Concat(xs.to_vec()), value))
    }

    /// Channels `start .. start + len` of an NCHW tensor.
    pub fn slice_channels(&mut self, x: Var, start: usize, len: usize) -> Result<Var> {
        let value = self.value(x).channels(start, len)?;
        Ok(self.push(Op::SliceChannels(x, start, len), value))
    }

    /// Sum of all elements, as a scalar.
    pub fn sum(&mut self, x: Var) -> Var {
        let s: T = self.value(x).data().iter().copied().sum();
        self.push(Op::Sum(x), Tensor::scalar(s))
    }

    /// Mean of all elements (`sum` then `scale`).
    pub fn mean(&mut self, x: Var) -> Var {
        let n = self.value(x).len().max(1);
        let s = self.sum(x);
        self.scale(s, 1.0 / n as f64)
    }

    /// `log softmax` over channels, fused (subtracting the per-cell maximum) for stability.
    pub fn log_softmax_channels(&mut self, x: Var) -> Result<Var> {
        let vx = self.value(x);
        let [n, c, h, w] = vx.dims4("log_softmax_channels")?;
        let hw = h * w;
        let mut out = vx.data().to_vec();
        for s in 0..n {
            let block = &mut out[s * c * hw..(s + 1) * c * hw];
            for p in 0..hw {
                let m = (0..c).map(|k| block[k * hw + p]).fold(block[p], T::max);
                let lse = (0..c).map(|k| (block[k * hw + p] - m).exp()).sum::<T>().ln() + m;
                (0..c).for_each(|k| block[k * hw + p] -= lse);
            }
        }
        let value = Tensor::from_vec(vx.shape(), out)?;
        Ok(self.push(Op::LogSoftmaxChannels(x), value))
    }

    /// Gradients of the scalar `loss` with respect to every node that depends on a parameter.
    pub fn backward(&self, loss: Var) -> Result<Grads<T>> {
        self.backward_impl(loss, true)
    }

    /// As [`Tape::backward`], keeping only the parameters' gradients.
    pub fn param_grads(&self, loss: Var) -> Result<Grads<T>> {
        self.backward_impl(loss, false)
    }

    fn backward_impl(&self, loss: Var, keep_all: bool) -> Result<Grads<T>> {
        let shape = self.value(loss).shape();
        if self.value(loss).len() != 1 {
            return Err(Error::shape(
                "backward",
                &[shape],
                "the loss must be a single element; use backward_with_seed for a tensor",
            ));
        }
        self.sweep(loss, &Tensor::full(shape, T::ONE), keep_all)
    }

    /// Reverse sweep starting at `output` with the output gradient `seed` (same shape): the
    /// equivalent of `torch.autograd.backward([output], [seed])`. Every node's gradient is kept
    /// (for inspection); [`Tape::param_grads_with_seed`] keeps only the parameters'.
    pub fn backward_with_seed(&self, output: Var, seed: &Tensor<T>) -> Result<Grads<T>> {
        self.sweep(output, seed, true)
    }

    /// As [`Tape::backward_with_seed`], but an intermediate node's gradient is freed as soon as
    /// it has been passed on, and only parameters' gradients are returned (training uses this:
    /// the freed buffers are reused at once instead of piling up).
    pub fn param_grads_with_seed(&self, output: Var, seed: &Tensor<T>) -> Result<Grads<T>> {
        self.sweep(output, seed, false)
    }

    fn sweep(&self, output: Var, seed: &Tensor<T>, keep_all: bool) -> Result<Grads<T>> {
        seed.expect_shape("backward_with_seed", self.value(output).shape())?;
        let mut grads: Vec<Option<Tensor<T>>> = (0..=output.0).map(|_| None).collect();
        grads[output.0] = Some(seed.clone());
        for id in (0..=output.0).rev() {
            let node = &self.nodes[id];
            if !node.requires_grad {
                continue;
            }
            let Some(g) = grads[id].take() else { continue };
            let contributions = self.node_backward(id, &g)?;
            if keep_all || node.op == Op::Param {
                grads[id] = Some(g);
            }
            for (v, mut contrib) in contributions {
                if !self.nodes[v.0].requires_grad {
                    continue;
                }
                if let Some(f) = &self.fault {
                    if f.op == node.op.name() {
                        let k = T::from_f64(f.factor);
                        contrib.data_mut().iter_mut().for_each(|x| *x *= k);
                    }
                }
                match &mut grads[v.0] {
                    Some(acc) => acc.data_mut().iter_mut().zip(contrib.data()).for_each(|(a, &b)| *a += b),
                    slot @ None => *slot = Some(contrib),
                }
            }
        }
        Ok(Grads { grads })
    }

    /// The backward rule of one node: the gradient contributions to its inputs.
    fn node_backward(&self, id: usize, g: &Tensor<T>) -> Result<Vec<(Var, Tensor<T>)>> {
        let needs = |v: &Var| self.nodes[v.0].requires_grad;
        let node = &self.nodes[id];
        Ok(match &node.op {
            Op::Input | Op::Param => vec![],
            Op::Add(a, b) => vec![(*a, g.clone()), (*b, g.clone())],
            Op::Sub(a, b) => vec![(*a, g.clone()), (*b, g.map(|v| -v))],
            Op::Mul(a, b) => {
                let (va, vb) = (self.value(*a), self.value(*b));
                vec![
                    (*a, g.zip_map(vb, "mul backward", |g, b| g * b)?),
                    (*b, g.zip_map(va, "mul backward", |g, a| g * a)?),
                ]
            }
            Op::AddChannel(x, b) => vec![(*x, g.clone()), (*b, g.sum_channels("add_channel backward")?)],
            Op::MulChannel(x, s) => {
                let (vx, vs) = (self.value(*x), self.value(*s));
                let ds = if needs(s) {
                    g.zip_map(vx, "mul_channel backward", |g, x| g * x)?.sum_channels("mul_channel backward")?
                } else {
                    Tensor::zeros(vs.shape())
                };
                vec![(*x, g.map_channels(vs, "mul_channel backward", |g, s| g * s)?), (*s, ds)]
            }
            Op::Scale(x, alpha) => {
                let a = T::from_f64(*alpha);
                vec![(*x, g.map(|v| v * a))]
            }
            Op::Relu(x) => {
                // Zero where the output is: the ReLU was inactive (or its input was exactly 0).
                vec![(*x, g.zip_map(&node.value, "relu backward", |g, y| if y <= T::ZERO { T::ZERO } else { g })?)]
            }
            Op::Conv2d(x, w, b, p) => {
                let need = [needs(x), needs(w), b.as_ref().is_some_and(needs)];
                let bias = b.map(|b| self.value(b));
                let (dx, dw, db) = conv::backward(self.value(*x), self.value(*w), bias, &node.value, g, *p, need)?;
                let mut out: Vec<(Var, Tensor<T>)> = Vec::with_capacity(3);
                out.extend(dx.map(|d| (*x, d)));
                out.extend(dw.map(|d| (*w, d)));
                out.extend(b.zip(db));
                out
            }
            Op::Pad(x, pad, mode) => vec![(*x, pad::backward(g, self.value(*x).shape(), *pad, *mode)?)],
            Op::Concat(xs) => {
                // Each input's gradient is its channel range of the output's.
                let mut offset = 0;
                let mut out = Vec::with_capacity(xs.len());
                for &v in xs {
                    let c = self.value(v).shape()[1];
                    out.push((v, g.channels(offset, c)?));
                    offset += c;
                }
                out
            }
            Op::SliceChannels(x, start, len) => {
                // The output's gradient between zeros for the channels the slice left out.
                let [n, c, h, w] = self.value(*x).dims4("slice_channels backward")?;
                let (before, after) = (Tensor::zeros(&[n, *start, h, w]), Tensor::zeros(&[n, c - start - len, h, w]));
                vec![(*x, Tensor::concat_channels(&[&before, g, &after])?)]
            }
            Op::Sum(x) => {
                let g0 = g.data()[0];
                vec![(*x, Tensor::full(self.value(*x).shape(), g0))]
            }
            Op::LogSoftmaxChannels(x) => {
                // y = x − lse(x); dx = dy − softmax(x) · Σ_c dy, with softmax = exp(y).
                let y = &node.value;
                let [n, c, h, w] = y.dims4("log_softmax_channels backward")?;
                let hw = h * w;
                let mut dx = g.data().to_vec();
                for s in 0..n {
                    let base = s * c * hw;
                    for p in 0..hw {
                        let gsum: T = (0..c).map(|k| g.data()[base + k * hw + p]).sum();
                        for k in 0..c {
                            let i = base + k * hw + p;
                            dx[i] -= y.data()[i].exp() * gsum;
                        }
                    }
                }
                vec![(*x, Tensor::from_vec(y.shape(), dx)?)]
            }
        })
    }

    /// Lists the tape: every node with its op, inputs, shape and value norm, and the norm of
    /// its gradient when `grads` is given.
    pub fn listing(&self, grads: Option<&Grads<T>>) -> Vec<NodeInfo> {
        self.nodes
            .iter()
            .enumerate()
            .map(|(id, node)| NodeInfo {
                id,
                op: node.op.name(),
                label: node.label.clone(),
                inputs: node.op.inputs().iter().map(|v| v.0).collect(),
                shape: node.value.shape().to_vec(),
                value_norm: node.value.norm(),
                grad_norm: grads.and_then(|g| g.get(Var(id))).map(|t| t.norm()),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflection_padding_mirrors_without_repeating_the_edge() {
        // PyTorch: ReflectionPad2d(2) of [[0,1,2]] rows gives 2,1,0,1,2,1,0 along a row.
        let mut tape = Tape::<f64>::new();
        let x = tape.input(Tensor::from_vec(&[1, 1, 3, 3], (0..9).map(f64::from).collect()).unwrap());
        let y = tape.pad(x, 2, PadMode::Reflect).unwrap();
        let row: Vec<f64> = tape.value(y).data()[2 * 7..3 * 7].to_vec();
        assert_eq!(row, vec![2.0, 1.0, 0.0, 1.0, 2.0, 1.0, 0.0]);
        let z = tape.pad(x, 1, PadMode::Zero).unwrap();
        assert_eq!(tape.value(z).data()[0], 0.0);
        // Row 1, column 2 of the 5×5 result is the original (0, 1).
        assert_eq!(tape.value(z).data()[7], 1.0);
        assert!(tape.pad(x, 3, PadMode::Reflect).is_err());
    }

    /// Hand-derived: L = Σ relu(w·x + b) with x = [1, −2], w = 3, b = 1 gives outputs
    /// [4, −5] → relu [4, 0]; dL/dw = x₀ = 1 (only the first cell is active), dL/db = 1.
    #[test]
    fn hand_derived_conv_bias_relu_gradient() {
        let mut tape = Tape::<f64>::new();
        let x = tape.input(Tensor::from_vec(&[1, 1, 1, 2], vec![1.0, -2.0]).unwrap());
        let w = tape.param(Tensor::from_vec(&[1, 1, 1, 1], vec![3.0]).unwrap(), "w");
        let b = tape.param(Tensor::from_vec(&[1], vec![1.0]).unwrap(), "b");
        let y = tape.conv2d(x, w, None, Conv2dParams::plain(1, 1)).unwrap();
        let y = tape.add_channel(y, b).unwrap();
        let y = tape.relu(y);
        let loss = tape.sum(y);
        assert_eq!(tape.value(loss).data(), &[4.0]);
        let g = tape.backward(loss).unwrap();
        assert_eq!(g.get(w).unwrap().data(), &[1.0]);
        assert_eq!(g.get(b).unwrap().data(), &[1.0]);
        assert!(g.get(x).is_none(), "no gradient flows into data");
    }

    #[test]
    fn backward_with_seed_equals_backward_of_weighted_sum() {
        let mut tape = Tape::<f64>::new();
        let x = tape.param(Tensor::from_vec(&[1, 2, 2, 2], (0..8).map(|i| i as f64 - 3.5).collect()).unwrap(), "x");
        let y = tape.relu(x);
        let seed = Tensor::from_vec(&[1, 2, 2, 2], (0..8).map(|i| (i * i) as f64 * 0.1).collect()).unwrap();
        let g1 = tape.backward_with_seed(y, &seed).unwrap();
        let s = tape.input(seed.clone());
        let ys = tape.mul(y, s).unwrap();
        let loss = tape.sum(ys);
        let g2 = tape.backward(loss).unwrap();
        assert_eq!(g1.get(x).unwrap(), g2.get(x).unwrap());
    }

    /// The fused conv (padding, bias, ReLU) equals the composition of the primitives, in value
    /// and in every gradient.
    #[test]
    fn fused_conv_equals_pad_conv_bias_relu_composition() {
        let data = |n: usize, k: f64| (0..n).map(|i| (i as f64 * k).sin() * 1.3).collect::<Vec<_>>();
        let x0 = Tensor::from_vec(&[2, 3, 9, 8], data(432, 0.37)).unwrap();
        let w0 = Tensor::from_vec(&[4, 3, 3, 3], data(108, 0.91)).unwrap();
        let b0 = Tensor::from_vec(&[4], data(4, 2.3)).unwrap();
        let seed = Tensor::from_vec(&[2, 4, 9, 8], data(576, 0.13)).unwrap();
        let run = |fused: bool| {
            let mut t = Tape::<f64>::new();
            let (x, w, b) = (t.param(x0.clone(), "x"), t.param(w0.clone(), "w"), t.param(b0.clone(), "b"));
            let y = if fused {
                let p = Conv2dParams { pad: 2, pad_mode: PadMode::Reflect, relu: true, ..Conv2dParams::plain(3, 2) };
                t.conv2d(x, w, Some(b), p).unwrap()
            } else {
                let xp = t.pad(x, 2, PadMode::Reflect).unwrap();
                let c = t.conv2d(xp, w, None, Conv2dParams::plain(3, 2)).unwrap();
                let c = t.add_channel(c, b).unwrap();
                t.relu(c)
            };
            let g = t.backward_with_seed(y, &seed).unwrap();
            (t.value(y).clone(), [x, w, b].map(|v| g.get(v).unwrap().clone()))
        };
        let (yf, gf) = run(true);
        let (yc, gc) = run(false);
        assert!(yf.max_abs_diff(&yc).unwrap() < 1e-12);
        for (a, b) in gf.iter().zip(&gc) {
            assert!(a.max_abs_diff(b).unwrap() < 1e-12);
        }
    }

    #[test]
    fn param_grads_equal_full_backward_for_parameters() {
        let mut tape = Tape::<f64>::new();
        let w = tape.param(Tensor::from_vec(&[2, 1, 1, 1], vec![0.5, -1.5]).unwrap(), "w");
        let x = tape.input(Tensor::from_vec(&[1, 1, 2, 3], (0..6).map(f64::from).collect()).unwrap());
        let y = tape.conv2d(x, w, None, Conv2dParams::plain(1, 1)).unwrap();
        let r = tape.relu(y);
        let seed = Tensor::from_vec(&[1, 2, 2, 3], (0..12).map(|i| i as f64 - 4.0).collect()).unwrap();
        let all = tape.backward_with_seed(r, &seed).unwrap();
        let params = tape.param_grads_with_seed(r, &seed).unwrap();
        assert_eq!(all.get(w), params.get(w));
        assert!(all.get(y).is_some() && params.get(y).is_none(), "intermediates are freed");
    }

    #[test]
    fn errors_name_the_op_and_shapes() {
        let mut tape = Tape::<f32>::new();
        let a = tape.input(Tensor::zeros(&[1, 2, 3, 3]));
        let b = tape.input(Tensor::zeros(&[1, 3, 3, 3]));
        let e = tape.add(a, b).unwrap_err().to_string();
        assert!(e.contains("add") && e.contains("[1, 2, 3, 3]") && e.contains("[1, 3, 3, 3]"), "{e}");
        let bias = tape.input(Tensor::zeros(&[3]));
        assert!(tape.add_channel(a, bias).unwrap_err().to_string().contains("[2]"));
        assert!(tape.slice_channels(a, 1, 2).is_err());
        let s = tape.sum(a);
        assert!(tape.backward(a).is_err());
        assert!(tape.backward_with_seed(s, &Tensor::zeros(&[2])).is_err());
    }

    #[test]
    fn listing_shows_ops_shapes_and_gradient_norms() {
        let mut tape = Tape::<f32>::new();
        let x = tape.param(Tensor::full(&[1, 1, 2, 2], 2.0), "x");
        let y = tape.scale(x, 3.0);
        let l = tape.sum(y);
        let g = tape.backward(l).unwrap();
        let list = tape.listing(Some(&g));
        assert_eq!(list.len(), 3);
        assert_eq!(list[1].op, "scale");
        assert_eq!(list[0].grad_norm, Some(6.0)); // four cells with gradient 3
        assert!(list[0].to_string().contains("param"));
    }
}

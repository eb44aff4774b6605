//! The ONNX export: the graph, read back and run op by op as the ONNX spec defines Gemm, Elu, Sub
//! and Mul, gives the policy's actions; `onnxruntime` agrees (ignored: needs python3 with it).

mod common;
use common::*;
use prost::Message;
use quadwheel_rl::onnx::{ModelProto, TensorProto, FLOAT, OPSET};
use quadwheel_rl::policy::Policy;
use quadwheel_rl::VecEnv;

/// A small trained policy (with the empirical normaliser when asked) and its layout.
fn policy(dir: &std::path::Path, normalise: bool) -> (Policy, quadwheel_rl::PolicyLayout) {
    let t = trained_point_mass(dir, vec![16, 8], normalise, 3);
    let layout = t.env.layout();
    (
        Policy::load(&dir.join("policy.safetensors"), &layout).unwrap(),
        layout,
    )
}

fn floats(t: &TensorProto) -> Vec<f32> {
    assert_eq!(t.data_type, FLOAT);
    t.raw_data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Runs `model` on `obs` `[batch x d]` with the ONNX definitions of its ops.
fn run_graph(model: &ModelProto, obs: &[f32], batch: usize) -> Vec<f32> {
    let g = model.graph.as_ref().expect("graph");
    let mut vals: std::collections::HashMap<String, (Vec<f32>, Vec<usize>)> = g
        .initializer
        .iter()
        .map(|t| {
            let dims = t.dims.iter().map(|&d| d as usize).collect();
            (t.name.clone(), (floats(t), dims))
        })
        .collect();
    let d = obs.len() / batch;
    vals.insert("obs".into(), (obs.to_vec(), vec![batch, d]));
    for n in &g.node {
        let x = vals[&n.input[0]].clone();
        let out = match n.op_type.as_str() {
            "Gemm" => {
                let (w, wd) = &vals[&n.input[1]];
                let (b, _) = &vals[&n.input[2]];
                let (k, m) = (wd[0], wd[1]);
                assert_eq!(x.1, vec![batch, k]);
                let mut y = vec![0.0f32; batch * m];
                for r in 0..batch {
                    for j in 0..m {
                        let mut acc = b[j];
                        for i in 0..k {
                            acc += x.0[r * k + i] * w[i * m + j];
                        }
                        y[r * m + j] = acc;
                    }
                }
                (y, vec![batch, m])
            }
            "Elu" => (
                x.0.iter()
                    .map(|&v| if v > 0.0 { v } else { v.exp() - 1.0 })
                    .collect(),
                x.1,
            ),
            "Sub" | "Mul" => {
                // broadcast a [d] vector over the rows
                let (c, _) = &vals[&n.input[1]];
                let w = x.1[1];
                let y =
                    x.0.iter()
                        .enumerate()
                        .map(|(i, &v)| {
                            if n.op_type == "Sub" {
                                v - c[i % w]
                            } else {
                                v * c[i % w]
                            }
                        })
                        .collect();
                (y, x.1)
            }
            op => panic!("unexpected op {op}"),
        };
        vals.insert(n.output[0].clone(), out);
    }
    vals.remove("actions").expect("an `actions` output").0
}

fn sample_obs(batch: usize, d: usize) -> Vec<f32> {
    (0..batch * d)
        .map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 1.5)
        .collect()
}

#[test]
fn the_onnx_graph_computes_the_policys_actions() {
    for normalise in [false, true] {
        let dir = tmp_dir(&format!("onnx-{normalise}"));
        let (mut p, layout) = policy(&dir, normalise);
        let model = p
            .onnx_model(&[("robot_config".into(), "name = \"x\"".into())])
            .unwrap();
        // What a runtime reads first: IR, opset, the named input and output, the metadata.
        let bytes = model.encode_to_vec();
        let back = ModelProto::decode(bytes.as_slice()).unwrap();
        assert_eq!(back, model);
        assert_eq!(back.opset_import[0].version, OPSET);
        let g = back.graph.as_ref().unwrap();
        assert_eq!(
            (g.input[0].name.as_str(), g.output[0].name.as_str()),
            ("obs", "actions")
        );
        let ops: Vec<&str> = g.node.iter().map(|n| n.op_type.as_str()).collect();
        let expect: &[&str] = if normalise {
            &["Sub", "Mul", "Gemm", "Elu", "Gemm", "Elu", "Gemm"]
        } else {
            &["Gemm", "Elu", "Gemm", "Elu", "Gemm"]
        };
        assert_eq!(ops, expect);
        let meta: std::collections::HashMap<_, _> = back
            .metadata_props
            .iter()
            .map(|e| (e.key.as_str(), e.value.as_str()))
            .collect();
        let saved: quadwheel_rl::PolicyLayout = serde_json::from_str(meta["layout"]).unwrap();
        assert_eq!(saved, layout);
        assert_eq!(meta["iteration"], "2");
        assert_eq!(meta["robot_config"], "name = \"x\"");
        // Its actions are the policy's.
        let batch = 5;
        let obs = sample_obs(batch, p.obs_dim());
        let mut want = vec![0.0f32; batch * p.action_dim()];
        p.act(&obs, &mut want);
        let got = run_graph(&back, &obs, batch);
        for (a, b) in got.iter().zip(&want) {
            assert!(
                (a - b).abs() < 1e-5,
                "onnx {a} vs policy {b} (normalise {normalise})"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// onnxruntime on the exported file gives the policy's actions. Run with
/// `QW_ONNX_PYTHON=/path/to/python cargo test -p quadwheel-rl --test onnx -- --ignored`
/// (a python with `onnxruntime` and `numpy`; `python3` when unset).
#[test]
#[ignore = "needs python3 with onnxruntime and numpy"]
fn onnxruntime_runs_the_exported_policy() {
    let python = std::env::var("QW_ONNX_PYTHON").unwrap_or_else(|_| "python3".into());
    for normalise in [false, true] {
        let dir = tmp_dir(&format!("onnx-ort-{normalise}"));
        let (mut p, _) = policy(&dir, normalise);
        let path = dir.join("policy.onnx");
        quadwheel_rl::onnx::write_model(&path, &p.onnx_model(&[]).unwrap()).unwrap();
        let batch = 7;
        let obs = sample_obs(batch, p.obs_dim());
        let mut want = vec![0.0f32; batch * p.action_dim()];
        p.act(&obs, &mut want);
        let obs_text: Vec<String> = obs.iter().map(|v| format!("{v:e}")).collect();
        let script = format!(
            "import numpy as np, onnxruntime as ort\n\
             s = ort.InferenceSession('{}', providers=['CPUExecutionProvider'])\n\
             x = np.array([{}], dtype=np.float32).reshape({batch}, -1)\n\
             print(' '.join(repr(float(v)) for v in s.run(['actions'], {{'obs': x}})[0].ravel()))\n",
            path.display(),
            obs_text.join(",")
        );
        let out = std::process::Command::new(&python)
            .args(["-c", &script])
            .output()
            .expect("running python");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got: Vec<f32> = String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .map(|s| s.parse().unwrap())
            .collect();
        assert_eq!(got.len(), want.len());
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "onnxruntime {a} vs policy {b}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

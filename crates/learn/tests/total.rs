//! Every predictor is total: NaN, infinite, huge or wrongly sized queries return (a stated
//! "no answer" or a finite answer) and never panic or loop; stored objects with inconsistent
//! fields are refused by their `check` or on reading, naming the field.

use proptest::prelude::*;
use serde_json::{Value, json};
use wristemg_learn::{
    Knn, KnnAlgorithm, KnnParams, KnnPrediction, Matrix, Pca, RegressionTree, Standardiser,
    TrainForm, TreeParams,
};

/// An edit of a stored object's JSON.
type Edit = Box<dyn Fn(&mut Value)>;

/// Two separated clusters in `d` dimensions, `n` points each, labels 2 and 5.
fn clusters(n: usize, d: usize) -> (Matrix, Vec<u8>, Vec<f64>) {
    let mut data = Vec::new();
    let mut labels = Vec::new();
    let mut target = Vec::new();
    for i in 0..2 * n {
        let c = if i < n { 0.0 } else { 10.0 };
        for j in 0..d {
            data.push(c + ((i * 7 + j * 3) % 11) as f64 * 0.1);
        }
        labels.push(if i < n { 2 } else { 5 });
        target.push(c + (i % 5) as f64);
    }
    (Matrix::new(2 * n, d, data).unwrap(), labels, target)
}

fn knns() -> Vec<Knn> {
    let mut out = Vec::new();
    for (n, d) in [(100, 3), (100, 12), (5, 2)] {
        let (x, y, _) = clusters(n, d);
        for algorithm in [
            KnnAlgorithm::Auto,
            KnnAlgorithm::Brute,
            KnnAlgorithm::KdTree,
            KnnAlgorithm::Screen,
        ] {
            out.push(Knn::fit(&x, &y, KnnParams { k: 5, algorithm }).unwrap());
        }
    }
    out
}

/// A value drawn from the troublesome ones and ordinary ones.
fn nasty() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e160),
        Just(-1e300),
        Just(f64::MAX),
        -20.0..20.0f64,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn knn_never_panics_and_says_when_it_has_no_answer(
        q in prop::collection::vec(nasty(), 0..14),
    ) {
        for knn in knns() {
            let mut s = knn.scratch();
            let p = knn.predict_into(&q, &mut s);
            let usable = q.len() == knn.dims() && q.iter().all(|v| v.is_finite());
            if usable {
                prop_assert!(p.is_answer(), "{p:?}");
                prop_assert!([2, 5].contains(&p.class), "{p:?}");
                prop_assert_eq!(p, knn.predict_exhaustive(&q));
            } else {
                prop_assert_eq!(p, KnnPrediction::NONE);
                prop_assert_eq!(knn.predict_exhaustive(&q), KnnPrediction::NONE);
            }
            // The next ordinary query is answered as by a fresh scratch.
            let ok = vec![10.0; knn.dims()];
            prop_assert_eq!(
                knn.predict_into(&ok, &mut s),
                knn.predict_into(&ok, &mut knn.scratch())
            );
        }
    }

    #[test]
    fn standardiser_pca_and_tree_never_panic(
        q in prop::collection::vec(nasty(), 0..10),
    ) {
        let (x, _, y) = clusters(40, 4);
        let s = Standardiser::fit(&x).unwrap();
        let mut row = q.clone();
        s.transform_row(&mut row);
        let pca = Pca::fit(&x, 0.99).unwrap();
        let mut out = vec![0.0; pca.n_components()];
        pca.transform_row_into(&q, &mut out);
        let t = RegressionTree::fit(&x, &y, TreeParams { min_samples_leaf: 2, ..TreeParams::default() })
            .unwrap();
        let v = t.predict_one(&q);
        // An answer is one of the training targets' leaf means (finite), or NaN.
        prop_assert!(v.is_nan() || (0.0..=14.0).contains(&v), "{v}");
        if q.len() >= 4 && q[..4].iter().all(|v| !v.is_nan()) {
            prop_assert!(v.is_finite());
        }
    }
}

#[test]
fn one_huge_finite_query_overflows_to_infinite_distances_and_still_votes() {
    // 1e160 squared is infinite: every distance ties at +inf, so the k lowest indices vote.
    for knn in knns() {
        let q = vec![1e160; knn.dims()];
        let p = knn.predict_into(&q, &mut knn.scratch());
        assert!(p.is_answer(), "{p:?}");
        assert_eq!(p.class, 2, "lowest training indices are class 2");
    }
}

#[test]
fn a_scratch_of_another_model_gives_no_answer() {
    let all = knns();
    let (a, b) = (&all[0], &all[4]); // 3 and 12 dimensions
    let mut s = b.scratch();
    assert_eq!(a.predict_into(&[0.0; 3], &mut s), KnnPrediction::NONE);
}

fn tree_json() -> (RegressionTree, Value) {
    let (x, _, y) = clusters(40, 3);
    let t = RegressionTree::fit(
        &x,
        &y,
        TreeParams {
            min_samples_leaf: 4,
            ..TreeParams::default()
        },
    )
    .unwrap();
    assert!(t.n_nodes() >= 3 && t.check().is_ok());
    let v = serde_json::to_value(&t).unwrap();
    (t, v)
}

/// Why a stored tree is refused: reading it runs `RegressionTree::check`, so a tree that
/// fails it is never built.
fn refusal(v: &Value) -> String {
    match serde_json::from_value::<RegressionTree>(v.clone()) {
        Ok(t) => panic!("accepted: {t:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_cyclic_tree_is_refused_by_check_and_cannot_loop() {
    let (_, mut v) = tree_json();
    // The root's left child points back at the root.
    v["nodes"][0]["left"] = json!(0);
    v["nodes"][0]["right"] = json!(0);
    let e = refusal(&v);
    assert!(e.contains("nodes[0].left") && e.contains("loop"), "{e}");
}

#[test]
fn stored_trees_with_bad_indices_or_numbers_are_refused() {
    let (good, v) = tree_json();
    let n = good.n_nodes();
    let split = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .position(|n| n["feature"] != json!(u32::MAX))
        .unwrap();
    let cases: Vec<(Edit, String)> = vec![
        (
            Box::new(move |v| v["nodes"][split]["right"] = json!(n + 5)),
            format!("nodes[{split}].right"),
        ),
        (
            Box::new(move |v| v["nodes"][split]["feature"] = json!(3)),
            format!("nodes[{split}].feature"),
        ),
        (Box::new(|v| v["dims"] = json!(0)), "dims".to_string()),
        (Box::new(|v| v["nodes"] = json!([])), "nodes".to_string()),
    ];
    for (edit, field) in cases {
        let mut w = v.clone();
        edit(&mut w);
        let e = refusal(&w);
        assert!(e.starts_with(&field), "{field}: {e}");
    }
    // A DAG (two parents for one node) is refused too.
    let mut w = v.clone();
    let right = w["nodes"][split]["right"].clone();
    w["nodes"][split]["left"] = right;
    let e = refusal(&w);
    assert!(e.contains("already the child"), "{e}");
    // JSON cannot hold NaN: serde_json reads a null number as an error.
    let mut w = v;
    w["nodes"][0]["value"] = Value::Null;
    assert!(serde_json::from_value::<RegressionTree>(w).is_err());
}

#[test]
fn stored_standardiser_and_pca_are_checked() {
    let (x, _, _) = clusters(20, 3);
    let s = Standardiser::fit(&x).unwrap();
    let mut v = serde_json::to_value(&s).unwrap();
    v["scale"][1] = json!(0.0);
    let e = serde_json::from_value::<Standardiser>(v.clone())
        .unwrap()
        .check()
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("scale[1]") && e.contains("positive"), "{e}");
    v["scale"].as_array_mut().unwrap().pop();
    let e = serde_json::from_value::<Standardiser>(v)
        .unwrap()
        .check()
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("scale"), "{e}");

    let p = Pca::fit(&x, 0.99).unwrap();
    let mut v = serde_json::to_value(&p).unwrap();
    v["mean"].as_array_mut().unwrap().push(json!(1.0));
    let bad: Pca = serde_json::from_value(v).unwrap();
    let e = bad.check().unwrap_err().to_string();
    assert!(e.starts_with("components.rows"), "{e}");
    // Still no panic on projection with the inconsistent shape.
    let mut out = vec![0.0; bad.n_components()];
    bad.transform_row_into(&[1.0; 4], &mut out);
}

#[test]
fn a_matrix_shorter_than_its_stated_size_is_refused_on_reading() {
    let e = serde_json::from_value::<Matrix>(json!({"rows": 3, "cols": 2, "data": [1.0, 2.0]}))
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 rows x 2 columns holds 2 values"), "{e}");
    let e = serde_json::from_value::<Matrix>(
        json!({"rows": usize::MAX, "cols": 2, "data": [1.0, 2.0]}),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("holds 2 values"), "{e}");
}

#[test]
fn stored_knns_with_bad_fields_are_refused_naming_the_field() {
    let (x, y, _) = clusters(10, 2);
    let mut knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|v| v["k"] = json!(21)), "k: 21 neighbours"),
        (Box::new(|v| v["k"] = json!(0)), "k: 0 neighbours"),
        (Box::new(|v| v["labels"][3] = json!(9)), "labels[3]"),
        (
            Box::new(|v| {
                v["labels"].as_array_mut().unwrap().pop();
            }),
            "labels:",
        ),
        (
            Box::new(|v| v["n_classes"] = json!(1_000_000_000_000u64)),
            "n_classes",
        ),
        (Box::new(|v| v["dims"] = json!(3)), "train.cols"),
        (
            Box::new(|v| v["train"]["rows"] = json!(21)),
            // "... holds 40 values" (decimals), "... holds 20 rows of 2 values" (base64 rows)
            "matrix of 21 rows x 2 columns holds ",
        ),
        // JSON has no NaN: a number replaced by null is a type error.
        (Box::new(|v| v["train"]["data"][5] = Value::Null), "null"),
    ];
    // Both stored forms of the training set: decimals (model files up to version 4) and one
    // base64 string per row (version 5).
    for form in [TrainForm::Decimal, TrainForm::Packed] {
        knn.set_train_form(form);
        let v = serde_json::to_value(&knn).unwrap();
        for (edit, want) in &cases {
            let mut w = v.clone();
            edit(&mut w);
            match serde_json::from_value::<Knn>(w) {
                Ok(_) => panic!("{form:?}: accepted: {want}"),
                Err(e) => assert!(e.to_string().contains(want), "{form:?}: {want}: {e}"),
            }
        }
    }
}

//! Inputs found by the fuzzers (`fuzz/`, `.ci/fuzz run`) that crashed this crate, kept as
//! tests. Each builds its input here from synthetic data (never from the shared data).

use wristemg_learn::{Knn, KnnParams, Matrix, Pca, TrainForm};

/// A matrix whose `data` holds fewer values than `rows * cols` says: the `model_load` fuzzer
/// cut entries from a KNN training set in a model file, and building the search index on load
/// indexed past the end (a panic in `KdTree::build_node`). Loading must refuse it instead.
#[test]
fn knn_with_a_short_training_matrix_is_refused_not_a_panic() {
    let rows: Vec<[f64; 3]> = (0..40)
        .map(|i| [i as f64, (i * 7 % 11) as f64, (i % 5) as f64 * 0.5])
        .collect();
    let x = Matrix::from_rows(&rows).unwrap();
    let y: Vec<u8> = (0..40).map(|i| (i % 3) as u8).collect();
    let mut knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
    // The decimal form (model files up to version 4) cut to 100 of 120 values, and the base64
    // form (one string per row, version 5) cut to 30 of 40 rows.
    for (form, keep) in [(TrainForm::Decimal, 100), (TrainForm::Packed, 30)] {
        knn.set_train_form(form);
        let mut json: serde_json::Value = serde_json::to_value(&knn).unwrap();
        // Cut the stored training values short, as the fuzzer did (rows and cols unchanged).
        json["train"]["data"].as_array_mut().unwrap().truncate(keep);
        let text = serde_json::to_string(&json).unwrap();
        let r = std::panic::catch_unwind(|| serde_json::from_str::<Knn>(&text).map(|_| ()));
        let r = r.expect("loading a KNN with a short training matrix panicked");
        let e = r.expect_err("a KNN with a short training matrix was accepted");
        assert!(e.to_string().contains("matrix"), "unclear error: {e}");
    }
    // The unchanged file still loads (the check does not refuse good models).
    let good = serde_json::to_string(&knn).unwrap();
    assert_eq!(serde_json::from_str::<Knn>(&good).unwrap(), knn);
}

/// The same cut in any stored matrix (here a PCA's components, and a size whose product
/// overflows) is refused when the file is read.
#[test]
fn stored_matrices_must_hold_rows_times_cols_values() {
    let x = Matrix::from_rows(&[[0.0, 1.0], [1.0, 2.5], [2.0, 4.5], [3.0, 6.0]]).unwrap();
    let pca = Pca::fit(&x, 1.0).unwrap();
    let mut json = serde_json::to_value(&pca).unwrap();
    json["components"]["data"].as_array_mut().unwrap().pop();
    assert!(serde_json::from_value::<Pca>(json).is_err());
    let huge = format!(r#"{{"rows":{},"cols":2,"data":[1.0,2.0]}}"#, usize::MAX);
    assert!(serde_json::from_str::<Matrix>(&huge).is_err());
    let ok: Matrix = serde_json::from_str(r#"{"rows":1,"cols":2,"data":[1.0,2.0]}"#).unwrap();
    assert_eq!(ok, Matrix::new(1, 2, vec![1.0, 2.0]).unwrap());
}

/// The `model_load` fuzzer turned a regression tree's right child into the node itself
/// (`right: 2` on node 2): `leaf_of` then looped forever on the engine thread (a libFuzzer
/// timeout). A stored tree must have its children after their parent and in range, and split
/// features below its dimension.
#[test]
fn tree_with_a_child_pointing_back_is_refused_not_a_hang() {
    use wristemg_learn::{RegressionTree, TreeParams};
    let rows: Vec<[f64; 2]> = (0..60).map(|i| [i as f64, (i * 13 % 7) as f64]).collect();
    let x = Matrix::from_rows(&rows).unwrap();
    let y: Vec<f64> = (0..60)
        .map(|i| if i < 30 { 1.0 } else { 4.0 + (i % 3) as f64 })
        .collect();
    let p = TreeParams {
        min_samples_leaf: 5,
        ..TreeParams::default()
    };
    let tree = RegressionTree::fit(&x, &y, p).unwrap();
    let good = serde_json::to_value(&tree).unwrap();
    assert!(
        good["nodes"].as_array().unwrap().len() >= 3,
        "the tree should split"
    );
    let edits: [(&str, &str, serde_json::Value); 4] = [
        ("a child pointing at its own node", "right", 0.into()),
        ("a child pointing back at the root", "left", 0.into()),
        ("a child past the last node", "left", 10_000.into()),
        ("a split feature past the dimension", "feature", 2.into()),
    ];
    for (what, field, value) in edits {
        let mut v = good.clone();
        v["nodes"][0][field] = value;
        let text = v.to_string();
        // On a thread, so that a regression shows as a timeout failure, not a hung test.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let r =
                serde_json::from_str::<RegressionTree>(&text).map(|t| t.predict_one(&[0.0, 0.0]));
            let _ = tx.send(r.is_err());
        });
        let refused = rx
            .recv_timeout(std::time::Duration::from_secs(10))
            .unwrap_or_else(|_| panic!("{what}: loading or predicting hung or panicked"));
        assert!(refused, "{what} was accepted");
    }
    let back: RegressionTree = serde_json::from_value(good).unwrap();
    assert_eq!(back, tree);
}

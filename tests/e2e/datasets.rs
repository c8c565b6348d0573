use serde_json::{Value, json};

use crate::util::*;

crate::on_both_backends!(
    upload_raw_and_multipart_dedupe_list_get_csv_delete,
    large_transient_goes_to_a_file_and_round_trips,
);

async fn upload_raw_and_multipart_dedupe_list_get_csv_delete(backend: Backend) {
    let dir = TempDir::new("ds");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let csv = small_static_csv();
    let (st, ds) = upload(&p, "name=bench1&kind=static&engine=light_duty", &csv).await;
    assert_eq!(st, 201, "{ds}");
    assert_eq!(ds["rows"], 3);
    assert_eq!(
        ds["columns"],
        json!(["point_id", "n_e", "m_f", "nox", "pm"])
    );
    assert_eq!(ds["meta"]["displacement"], 2.987e-3);
    let id = ds["id"].as_str().unwrap().to_string();

    assert_eq!(ds["existing"], false);
    // Same bytes and metadata again: the existing dataset, 200.
    let (st, again) = upload(&p, "name=bench1&kind=static&engine=light_duty", &csv).await;
    assert_eq!((st, again["id"].as_str()), (200, Some(id.as_str())));
    assert_eq!(again["existing"], true);

    // Multipart with explicit metadata.
    let meta = json!({"name": "mp", "kind": "table", "meta": {"name": "e", "displacement": 0.002, "stroke": 0.09,
        "cylinders": 4, "compression_ratio": 16.5}});
    let form = reqwest::multipart::Form::new()
        .text("meta", meta.to_string())
        .part(
            "csv",
            reqwest::multipart::Part::bytes(b"a,b\n1,2\n3,4\n".to_vec()).file_name("t.csv"),
        );
    let r = client()
        .post(p.url("/api/v1/datasets"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let mp: Value = r.json().await.unwrap();
    assert_eq!(
        (
            mp["kind"].as_str(),
            mp["meta"]["lower_heating_value"].as_f64()
        ),
        (Some("table"), Some(42.8e6))
    );

    let (st, list) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!((st, list["datasets"].as_array().unwrap().len()), (200, 2));
    let (_, one) = get_json(&p, &format!("/api/v1/datasets/{id}")).await;
    let nox = one["stats"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "nox")
        .unwrap();
    assert_eq!(
        (nox["min"].as_f64(), nox["max"].as_f64()),
        (Some(1.0e-5), Some(6.0e-5))
    );
    assert!((nox["mean"].as_f64().unwrap() - 10.0e-5 / 3.0).abs() < 1e-18);
    assert_eq!(nox["unit"], "kg/s", "the unit of docs/data-format.md");

    // CSV back: values round-trip exactly.
    let back = client()
        .get(p.url(&format!("/api/v1/datasets/{id}/csv")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let t0 = calib_worker_csv(&csv);
    let t1 = calib_worker_csv(&back);
    assert_eq!(t0, t1);

    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    let (st, e) = get_json(&p, &format!("/api/v1/datasets/{id}")).await;
    assert_eq!((st, e["error"]["code"].as_str()), (404, Some("not_found")));
    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
}

/// Parses the CSV as the server does, to compare values bit for bit.
fn calib_worker_csv(bytes: &[u8]) -> Vec<(String, Vec<u64>)> {
    let text = std::str::from_utf8(bytes).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: Vec<(String, Vec<u64>)> = names.iter().map(|n| (n.clone(), vec![])).collect();
    for l in lines {
        for (i, cell) in l.split(',').enumerate() {
            let bits = cell
                .parse::<f64>()
                .map(f64::to_bits)
                .unwrap_or_else(|_| cell.len() as u64);
            cols[i].1.push(bits);
        }
    }
    cols.sort();
    cols
}

#[tokio::test]
async fn refusals_name_line_column_and_field_and_store_nothing() {
    let dir = TempDir::new("refuse");
    let p = Proc::serve(&dir.db(), &["--upload-limit", "2KiB"]);
    let cases: Vec<(&str, &[u8], u16, Value)> = vec![
        (
            "name=a&kind=static",
            b"n_e,m_f\n1000,0.001\n1000,abc\n",
            422,
            json!({"line": 3, "column": 2, "rule": "not_a_number"}),
        ),
        (
            "name=a&kind=static",
            b"n_e,m_f\n1000\n",
            422,
            json!({"line": 2, "rule": "wrong_field_count"}),
        ),
        (
            "name=a&kind=static",
            b"n_e,n_e\n1,2\n",
            422,
            json!({"line": 1, "column": 2, "rule": "duplicate_column_name"}),
        ),
        (
            "name=a&kind=static",
            b"n_e,nox\n1,2\n",
            422,
            json!({"rule": "missing_column", "column_name": "m_f"}),
        ),
        (
            "name=a&kind=transient",
            b"t,n_e,m_f\n0,1,1\n0,1,1\n",
            422,
            json!({"line": 3, "rule": "time_not_increasing"}),
        ),
        (
            "name=a&kind=static",
            b"n_e,m_f,p_2[bar]\n1,1,1\n",
            422,
            json!({"line": 1, "column": 3, "rule": "unit_mismatch"}),
        ),
        (
            "name=a&kind=static",
            b"n_e,m_f\n1,-0.1\n",
            422,
            json!({"line": 2, "column": 2, "rule": "out_of_range"}),
        ),
        (
            "name=a&kind=table",
            b"a\nNaN\n",
            422,
            json!({"line": 2, "rule": "not_finite"}),
        ),
        (
            "name=a&kind=bogus",
            b"a\n1\n",
            422,
            json!({"field": "kind"}),
        ),
        ("kind=table", b"a\n1\n", 422, json!({"field": "name"})),
        (
            "name=a&kind=table&engine=v12",
            b"a\n1\n",
            422,
            json!({"field": "engine"}),
        ),
        (
            "name=a&kind=table&meta=%7B%22name%22%3A%22x%22%7D",
            b"a\n1\n",
            422,
            json!({"field": "meta"}),
        ),
        (
            "name=a&kind=table&meta=%7B%22name%22%3A%22x%22%2C%22displacement%22%3A-1%2C%22stroke%22%3A0.1%2C%22cylinders%22%3A4%2C%22compression_ratio%22%3A17%7D",
            b"a\n1\n",
            422,
            json!({"field": "meta.displacement"}),
        ),
        ("name=a&kind=table&colour=red", b"a\n1\n", 400, json!({})),
    ];
    for (q, body, status, details) in cases {
        let (st, e) = upload(&p, q, body).await;
        assert_eq!(st, status, "{q}: {e}");
        for (k, v) in details.as_object().unwrap() {
            assert_eq!(&e["error"]["details"][k], v, "{q}: {e}");
        }
        assert!(
            e["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty())
        );
    }
    // Too large: 413, raw and multipart.
    let big = format!("a\n{}", "1\n".repeat(2000));
    let (st, e) = upload(&p, "name=big&kind=table", big.as_bytes()).await;
    assert_eq!((st, e["error"]["code"].as_str()), (413, Some("too_large")));
    let form = reqwest::multipart::Form::new()
        .text("meta", json!({"name": "big", "kind": "table"}).to_string())
        .part(
            "csv",
            reqwest::multipart::Part::bytes(big.clone().into_bytes()),
        );
    let r = client()
        .post(p.url("/api/v1/datasets"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 413);
    let (_, list) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(
        list["datasets"].as_array().unwrap().len(),
        0,
        "a refused upload stores nothing"
    );
}

async fn large_transient_goes_to_a_file_and_round_trips(backend: Backend) {
    let dir = TempDir::new("big");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let mut csv = String::from("t,n_e,m_f,p_2\n");
    for i in 0..40_000 {
        let t = i as f64 * 0.01;
        csv.push_str(&format!(
            "{t},{},{},{}\n",
            2000.0 + (t * 3.1).sin(),
            0.001 + 1e-4 * (t * 7.3).cos(),
            1.1e5 + t / 3.0
        ));
    }
    let (st, ds) = upload(
        &p,
        "name=tr&kind=transient&engine=light_duty",
        csv.as_bytes(),
    )
    .await;
    assert_eq!(st, 201, "{ds}");
    // SQLite keeps large payloads in files beside the database; PostgreSQL keeps them all in it.
    let storage = match backend {
        Backend::Sqlite => "file",
        Backend::Postgres => "blob",
    };
    assert_eq!(ds["storage"], storage);
    let id = ds["id"].as_str().unwrap();
    let back = client()
        .get(p.url(&format!("/api/v1/datasets/{id}/csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let a: Vec<f64> = csv
        .lines()
        .skip(1)
        .flat_map(|l| {
            l.split(',')
                .map(|c| c.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    let b: Vec<f64> = back
        .lines()
        .skip(1)
        .flat_map(|l| {
            l.split(',')
                .map(|c| c.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

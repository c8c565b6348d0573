//! Small refusals that must be clean: the JSON envelope on every error,
//! bounded quotes of bad cells, name limits, docs/api.md's gRPC codes, and a full disk.

use std::process::Command;

use prost::bytes::{Buf, BufMut};
use serde_json::Value;

use crate::util::*;

async fn raw(req: reqwest::RequestBuilder) -> (u16, String, Value) {
    let r = req.send().await.unwrap();
    let st = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    (st, ct, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test]
async fn every_error_is_in_the_envelope() {
    let dir = TempDir::new("envelope");
    let p = Proc::serve(&dir.db(), &[]);
    let c = client();
    let long = format!("/api/v1/datasets?name={}", "x".repeat(10_000));
    let cases = [
        (c.get(p.url("/api/v1/nope")), 404),
        (c.get(p.url("/no-such-file.html")), 404),
        (c.delete(p.url("/api/v1/jobs")), 405),
        (c.get(p.url("/api/v1/jobs?colour=red")), 400),
        (c.get(p.url(&long)), 414),
        (
            c.post(p.url("/api/v1/datasets?name=a&kind=table&bogus=1"))
                .header("content-type", "text/csv")
                .body("a\n1\n"),
            400,
        ),
    ];
    for (req, status) in cases {
        let (st, ct, body) = raw(req).await;
        assert_eq!(st, status, "{body}");
        assert!(ct.starts_with("application/json"), "{status}: {ct}");
        assert!(
            body["error"]["code"].is_string()
                && !body["error"]["message"].as_str().unwrap().is_empty(),
            "{status}: {body}"
        );
    }
}

#[tokio::test]
async fn bad_cells_are_quoted_briefly_and_names_must_be_printable_and_short() {
    let dir = TempDir::new("names");
    let p = Proc::serve(&dir.db(), &[]);
    let cell = "7".repeat(10 << 20) + "x";
    let r = client()
        .post(p.url("/api/v1/datasets?name=big&kind=table"))
        .header("content-type", "text/csv")
        .body(format!("a,b\n1,{cell}\n"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let body = r.bytes().await.unwrap();
    assert!(
        body.len() < 2048,
        "a 10 MB cell gave a {} byte refusal",
        body.len()
    );
    for bad in [
        "a\0b",
        "two\nlines",
        "evil\u{202e}txt.csv",
        "\u{feff}bom",
        &"n".repeat(300),
    ] {
        let q = serde_urlencoded_pair("name", bad);
        let (st, e) = upload(&p, &format!("{q}&kind=table"), b"a\n1\n").await;
        assert_eq!(
            (st, e["error"]["details"]["field"].as_str()),
            (422, Some("name")),
            "{bad:?}: {e}"
        );
    }
    let (st, e) = upload(&p, "name=ok&kind=table", "a\u{202e}b,c\n1,2\n".as_bytes()).await;
    assert_eq!(
        (st, e["error"]["details"]["rule"].as_str()),
        (422, Some("unprintable_column_name")),
        "{e}"
    );
    let (_, list) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(list["datasets"].as_array().unwrap().len(), 0);
}

fn serde_urlencoded_pair(k: &str, v: &str) -> String {
    let enc: String = v
        .bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect();
    format!("{k}={enc}")
}

/// Sends and receives raw message bytes, so a test can send what no generated client would.
#[derive(Clone, Default)]
struct RawCodec;

struct RawCoder;

impl tonic::codec::Encoder for RawCoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawCoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        let mut v = vec![0; src.remaining()];
        src.copy_to_slice(&mut v);
        Ok(Some(v))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCoder;
    type Decoder = RawCoder;
    fn encoder(&mut self) -> RawCoder {
        RawCoder
    }
    fn decoder(&mut self) -> RawCoder {
        RawCoder
    }
}

/// Calls `calib.v1.Calibration/{method}` with `message` as the raw request bytes.
pub async fn raw_grpc_call(
    p: &Proc,
    method: &str,
    message: Vec<u8>,
) -> Result<Vec<u8>, tonic::Status> {
    let ch = tonic::transport::Channel::from_shared(p.url(""))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut g = tonic::client::Grpc::new(ch);
    g.ready().await.unwrap();
    let path = format!("/calib.v1.Calibration/{method}").parse().unwrap();
    g.unary(tonic::Request::new(message), path, RawCodec)
        .await
        .map(tonic::Response::into_inner)
}

async fn raw_grpc(p: &Proc, method: &str, message: Vec<u8>) -> tonic::Status {
    raw_grpc_call(p, method, message)
        .await
        .expect_err("the server must refuse this message")
}

#[tokio::test]
async fn grpc_refusals_use_the_codes_of_api_md() {
    let dir = TempDir::new("grpccodes");
    let p = Proc::serve(&dir.db(), &[]);
    // Field 1 as a length-delimited string that runs past the end: not protobuf.
    let e = raw_grpc(&p, "GetJob", vec![0x0a, 0xff, 0xff, 0x01, b'x']).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    let e = raw_grpc(&p, "SubmitJob", vec![0u8; 17 << 20]).await;
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    let (st, _) = get_json(&p, "/healthz").await;
    assert_eq!(st, 200);
}

/// A small tmpfs, unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(dir: std::path::PathBuf, size: &str) -> SmallDisk {
        std::fs::create_dir_all(&dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "mounting a tmpfs failed: this test needs root (a full disk cannot be faked)"
        );
        SmallDisk(dir)
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[tokio::test]
async fn a_full_disk_says_so_and_keeps_what_was_stored() {
    let dir = TempDir::new("full");
    let disk = SmallDisk::mount(dir.0.join("disk"), "6m");
    let mut p = Proc::serve(&disk.0.join("calib.db"), &[]);
    let (st, first) = upload(&p, "name=first&kind=table", b"a,b\n1,2\n").await;
    assert_eq!(st, 201, "{first}");
    let mut refused = None;
    for i in 0..20 {
        // Distinct bytes each time (the same bytes would share one payload file).
        let mut csv = crate::big::transient_csv(2 << 20);
        csv.extend(format!("{},2000,0.001,110000,0.5,0.2\n", 1e6 + i as f64).bytes());
        let (st, e) = upload(&p, &format!("name=t{i}&kind=transient"), &csv).await;
        assert!(st == 201 || st == 507, "upload {i}: {st} {e}");
        if st == 507 {
            refused = Some(e);
            break;
        }
    }
    let e = refused.expect("the disk never filled");
    assert_eq!(e["error"]["code"], "storage_full", "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("disk is full"),
        "{e}"
    );
    assert!(p.child.try_wait().unwrap().is_none(), "the server died");
    let (st, back) = get_json(
        &p,
        &format!("/api/v1/datasets/{}", first["id"].as_str().unwrap()),
    )
    .await;
    assert_eq!(st, 200, "{back}");
    p.kill();
    drop(p);
    drop(disk);
}

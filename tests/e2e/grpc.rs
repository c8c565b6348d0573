use std::time::Duration;

use calib_proto as pb;
use calib_proto::calibration_client::CalibrationClient;
use tokio_stream::StreamExt;

use crate::util::*;

async fn channel(p: &Proc) -> tonic::transport::Channel {
    tonic::transport::Channel::from_shared(p.url(""))
        .unwrap()
        .connect()
        .await
        .unwrap()
}

fn upload_stream(
    meta: pb::UploadMeta,
    bytes: Vec<u8>,
    chunk: usize,
) -> impl tokio_stream::Stream<Item = pb::UploadChunk> {
    let mut chunks = vec![pb::UploadChunk {
        part: Some(pb::upload_chunk::Part::Meta(meta)),
    }];
    chunks.extend(bytes.chunks(chunk).map(|c| pb::UploadChunk {
        part: Some(pb::upload_chunk::Part::Data(c.to_vec())),
    }));
    tokio_stream::iter(chunks)
}

#[tokio::test]
async fn upload_submit_watch_result_health_reflection() {
    let dir = TempDir::new("grpc");
    let p = Proc::serve(&dir.db(), &["--upload-limit", "64KiB"]);
    let ch = channel(&p).await;
    let mut c = CalibrationClient::new(ch.clone());

    let meta = pb::UploadMeta {
        name: "g".into(),
        kind: "static".into(),
        engine_ref: Some(pb::upload_meta::EngineRef::Engine("light_duty".into())),
    };
    let ds = c
        .upload_dataset(upload_stream(meta.clone(), small_static_csv(), 7))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((ds.rows, ds.existing, ds.stats.len()), (3, false, 4));
    let unit = |n: &str| {
        ds.stats
            .iter()
            .find(|s| s.name == n)
            .map(|s| s.unit.clone())
    };
    assert_eq!(
        unit("n_e").as_deref(),
        Some("rpm"),
        "units as docs/data-format.md"
    );
    let again = c
        .upload_dataset(upload_stream(meta.clone(), small_static_csv(), 1000))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((again.id.as_str(), again.existing), (ds.id.as_str(), true));

    // Too large: RESOURCE_EXHAUSTED. Bad CSV: INVALID_ARGUMENT with the line.
    let big = format!("n_e,m_f\n{}", "1000,0.001\n".repeat(8_000)).into_bytes();
    let e = c
        .upload_dataset(upload_stream(meta.clone(), big, 16 * 1024))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted);
    let e = c
        .upload_dataset(upload_stream(meta.clone(), b"n_e,m_f\n1,x\n".to_vec(), 100))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("line 2, column 2"), "{}", e.message());

    let e = c
        .get_dataset(pb::DatasetRef {
            id: "ds_nope".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    let e = c
        .submit_job(pb::JobSpec {
            datasets: vec!["ds_nope".into()],
            seed: None,
            params: Some(pb::job_spec::Params::Qss(pb::QssParams::default())),
            sweep: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    let e = c
        .submit_job(pb::JobSpec {
            datasets: vec![],
            seed: None,
            params: None,
            sweep: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);

    let qss_meta = pb::UploadMeta {
        name: "q".into(),
        ..meta.clone()
    };
    let qds = c
        .upload_dataset(upload_stream(qss_meta, qss_static_csv(), 64))
        .await
        .unwrap()
        .into_inner();
    let job = c
        .submit_job(pb::JobSpec {
            datasets: vec![qds.id.clone()],
            seed: Some(3),
            params: Some(pb::job_spec::Params::Qss(pb::QssParams {
                outputs: vec!["nox".into()],
                candidates: None,
                grid: Some(5),
            })),
            sweep: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(job.state, "queued");
    let mut events = c
        .watch_job(pb::JobRef { id: job.id.clone() })
        .await
        .unwrap()
        .into_inner();
    let mut last = None;
    while let Some(ev) = tokio::time::timeout(Duration::from_secs(30), events.next())
        .await
        .unwrap()
    {
        last = Some(ev.unwrap());
    }
    let Some(pb::job_event::Event::State(state)) = last.and_then(|e| e.event) else {
        panic!("no terminal event")
    };
    let j = c
        .get_job(pb::JobRef { id: job.id.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(state, j.state);
    assert!(
        j.claimed_by
            .as_deref()
            .is_some_and(|b| b.contains(" host=") && b.contains(" pid=")),
        "{j:?}"
    );
    if state == "succeeded" {
        let r = c
            .get_result(pb::JobRef { id: job.id.clone() })
            .await
            .unwrap()
            .into_inner();
        assert!(r.result_json.starts_with('{'));
    } else {
        let e = c
            .get_result(pb::JobRef { id: job.id.clone() })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::FailedPrecondition);
    }
    let e = c
        .cancel_job(pb::JobRef { id: job.id.clone() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition);
    let list = c
        .list_jobs(pb::ListJobsRequest {
            state: None,
            kind: Some("qss".into()),
            parent: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(list.jobs.len(), 1);

    // Health and reflection (v1 and v1alpha) for generic clients.
    let mut h = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    let s = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: "calib.v1.Calibration".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        s.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    {
        use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1::{
            ServerReflectionRequest, server_reflection_response::MessageResponse,
        };
        let mut r = ServerReflectionClient::new(ch.clone());
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut resp = r
            .server_reflection_info(tokio_stream::iter([req]))
            .await
            .unwrap()
            .into_inner();
        let first = resp.next().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(l)) = first.message_response else {
            panic!()
        };
        assert!(l.service.iter().any(|s| s.name == "calib.v1.Calibration"));
    }
    {
        use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1alpha::{
            ServerReflectionRequest, server_reflection_response::MessageResponse,
        };
        let mut r = ServerReflectionClient::new(ch);
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut resp = r
            .server_reflection_info(tokio_stream::iter([req]))
            .await
            .unwrap()
            .into_inner();
        let first = resp.next().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(l)) = first.message_response else {
            panic!()
        };
        assert!(l.service.iter().any(|s| s.name == "calib.v1.Calibration"));
    }
}

#[tokio::test]
async fn watch_job_streams_progress_then_the_terminal_state() {
    let dir = TempDir::new("grpcwatch");
    let p = Proc::serve(&dir.db(), &[]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &serde_json::json!({"kind": "spin", "params": {"seconds": 0.8}}),
    )
    .await;
    let mut c = CalibrationClient::new(channel(&p).await);
    let mut s = c
        .watch_job(pb::JobRef {
            id: job["id"].as_str().unwrap().into(),
        })
        .await
        .unwrap()
        .into_inner();
    let mut got = vec![];
    while let Some(ev) = s.next().await {
        got.push(ev.unwrap());
    }
    let (last, rest) = got.split_last().unwrap();
    assert!(matches!(&last.event, Some(pb::job_event::Event::State(s)) if s == "succeeded"));
    assert!(
        rest.len() >= 2
            && rest
                .iter()
                .all(|e| matches!(e.event, Some(pb::job_event::Event::Progress(_))))
    );
}

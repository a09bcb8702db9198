//! The HTTP side: the embedded page, the JSON API and the WebSocket stream.
//! Read-only: GET only, and whatever a viewer sends on its socket is read
//! and ignored (messages over 4 KiB close it).

use crate::SessionFacts;
use crate::hub::{GREETING_ROWS, Shared};
use crate::viewer::{Out, ViewerQueue};
use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde_json::json;
use std::sync::{Arc, Mutex};

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const STYLE_CSS: &str = include_str!("../assets/style.css");

/// Largest message a viewer may send, bytes.
const MAX_INCOMING: usize = 4096;

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    pub shared: Arc<Mutex<Shared>>,
    pub facts: Arc<SessionFacts>,
}

impl AppState {
    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Serves until the process ends.
pub async fn serve(listener: std::net::TcpListener, state: AppState) {
    let listener = match tokio::net::TcpListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            log::error!("dashboard: cannot use the listener: {e}");
            return;
        }
    };
    let app = Router::new()
        .route("/", get(|| async { asset("text/html; charset=utf-8", INDEX_HTML) }))
        .route("/app.js", get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }))
        .route("/style.css", get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }))
        .route("/api/status", get(status))
        .route("/api/alarms", get(alarms))
        .route("/ws", get(ws))
        .fallback(|| async {
            (StatusCode::NOT_FOUND, "not found: the dashboard serves /, /api/status, /api/alarms, /ws\n")
        })
        .with_state(state);
    if let Err(e) = axum::serve(listener, app).await {
        log::error!("dashboard: server stopped: {e}");
    }
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type), (header::CACHE_CONTROL, "no-cache")], body).into_response()
}

fn json_response(v: &serde_json::Value) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], v.to_string()).into_response()
}

/// `GET /api/status`: mode, frames, camera time, phase, active alarms, link figures.
async fn status(State(st): State<AppState>) -> Response {
    let s = st.lock();
    let last = s.last.clone().unwrap_or(serde_json::Value::Null);
    let v = json!({
        "mode": st.facts.mode,
        "session": *st.facts,
        "frames": s.frames,
        "t_s": last.get("t").cloned(),
        "phase": last.get("phase").cloned(),
        "active_alarms": s.active.iter().map(|(k, c, t)| json!({"kind": k, "channel": c, "t": t})).collect::<Vec<_>>(),
        "alarms": s.alarms.len(),
        "viewers": s.viewers.iter().filter(|v| !v.is_closed()).count(),
        "ended": s.ended,
        "link": {
            "frame_rate_hz": last.get("fps_camera").cloned(),
            "frames_per_wall_s": last.get("fps_wall").cloned(),
            "lag_ms": last.get("lag_ms").cloned(),
            "frames_dropped": last.get("dropped").cloned(),
            "frames_superseded": last.get("superseded").cloned(),
            "reconnects": last.get("reconnects").cloned(),
            "clock_rate": last.get("clock_rate").cloned(),
            "clock_ready": last.get("clock_ready").cloned(),
            "ffc_in_progress": last.get("ffc").cloned(),
            "events_dropped": last.get("events_dropped").cloned(),
        },
    });
    json_response(&v)
}

/// `GET /api/alarms`: every alarm so far, as the JSON lines' objects.
async fn alarms(State(st): State<AppState>) -> Response {
    let v = serde_json::to_value(&st.lock().alarms).unwrap_or(serde_json::Value::Null);
    json_response(&v)
}

async fn ws(upgrade: WebSocketUpgrade, State(st): State<AppState>) -> Response {
    upgrade.max_message_size(MAX_INCOMING).max_frame_size(MAX_INCOMING).on_upgrade(move |s| viewer(s, st))
}

/// The greeting a new viewer gets: facts, alarms, thinned history, commands, latest figures.
fn greeting(st: &AppState, s: &Shared) -> String {
    let n = s.history.len();
    let step = n.div_ceil(GREETING_ROWS).max(1);
    let rows: Vec<_> =
        s.history.iter().enumerate().filter(|(i, _)| i % step == 0 || *i + 1 == n).map(|(_, r)| r).collect();
    json!({
        "type": "hello",
        "session": *st.facts,
        "alarms": s.alarms,
        "history": rows,
        "commands": s.commands,
        "last": s.last,
        "ended": s.ended,
    })
    .to_string()
}

fn to_message(m: Out) -> Message {
    match m {
        Out::Text { json, .. } => Message::Text(json.into()),
        Out::Image(b) => Message::Binary(b),
    }
}

/// One viewer: the greeting, then whatever the hub queues, until either side closes.
async fn viewer(mut socket: WebSocket, st: AppState) {
    let q = Arc::new(ViewerQueue::default());
    {
        let mut s = st.lock();
        q.push(Out::Text { json: greeting(&st, &s), droppable: false });
        if let Some((cam, twin)) = &s.images {
            q.push(Out::Image(cam.clone()));
            if let Some(t) = twin {
                q.push(Out::Image(t.clone()));
            }
        }
        s.viewers.push(Arc::clone(&q));
    }
    loop {
        while let Some(m) = q.pop() {
            if socket.send(to_message(m)).await.is_err() {
                q.close();
                return;
            }
        }
        tokio::select! {
            () = q.notify.notified() => {}
            r = socket.recv() => match r {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => {
                    q.close();
                    return;
                }
                // Read-only: anything else a viewer says is ignored.
                Some(Ok(_)) => {}
            },
        }
    }
}

//! The HTTP and WebSocket server: the page at `/`, its WebSocket at `/ws`, both behind the
//! random token of the printed URL (as Jupyter does). The page can render only the volume the
//! server was started with: no request names a path.

use crate::protocol::{check_request, ClientMessage, ErrorReply, Hello, MAX_MESSAGE_BYTES};
use crate::render_loop::{Engine, Hub, Outgoing};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use sortfirst::Renderer;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;

/// Why the viewer could not start.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    #[error("cannot listen on {addr}: {source}")]
    Bind { addr: SocketAddr, source: std::io::Error },
    #[error("no random token: {0}")]
    Token(String),
    #[error("serving: {0}")]
    Serve(std::io::Error),
}

/// The page, with its script inlined (one request, behind the token).
const PAGE: &str = include_str!("page/index.html");
const SCRIPT: &str = include_str!("page/viewer.js");

struct App {
    hub: Arc<Hub>,
    token: String,
    /// The `hello` message every page gets on connecting.
    hello: String,
    page: String,
}

/// A started viewer: where it listens and the URL to open.
pub struct Running {
    pub addr: SocketAddr,
    pub token: String,
    hub: Arc<Hub>,
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    render: Option<std::thread::JoinHandle<()>>,
}

impl Running {
    /// The views' requests, for a caller that renders them itself ([`listen`]).
    pub fn hub(&self) -> Arc<Hub> {
        self.hub.clone()
    }

    /// The URL of the page, token included.
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.addr, self.token)
    }

    /// Serves until the server stops (an I/O error) or the task is dropped.
    pub async fn wait(mut self) -> Result<(), ViewerError> {
        let result = (&mut self.server).await;
        self.shutdown();
        match result {
            Ok(r) => r.map_err(ViewerError::Serve),
            Err(e) => Err(ViewerError::Serve(std::io::Error::other(e))),
        }
    }

    /// Stops serving and the render thread.
    pub fn shutdown(&mut self) {
        self.server.abort();
        self.hub.close();
        if let Some(t) = self.render.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Starts the viewer of `renderer` on `addr` (port 0: any free one), its render thread, and
/// the server task on the current tokio runtime.
pub async fn start(renderer: Renderer, hello: Hello, addr: SocketAddr) -> Result<Running, ViewerError> {
    let mut running = listen(hello, addr).await?;
    let hub = running.hub.clone();
    let engine = Engine::new(renderer);
    let render = std::thread::Builder::new()
        .name("sortfirst-viewer-render".into())
        .spawn(move || engine.run(&hub))
        .map_err(|e| ViewerError::Serve(std::io::Error::other(e)))?;
    running.render = Some(render);
    Ok(running)
}

/// The server alone, on `addr` with the current tokio runtime: the caller renders the hub's
/// requests on a thread of its own ([`Running::hub`] to [`Engine::serve`]). What rank 0 of a
/// session under `mpirun` does, whose MPI calls must come from the thread that started MPI.
pub async fn listen(hello: Hello, addr: SocketAddr) -> Result<Running, ViewerError> {
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(|source| ViewerError::Bind { addr, source })?;
    let addr = listener.local_addr().map_err(|source| ViewerError::Bind { addr, source })?;
    let token = random_token()?;
    let hub = Arc::new(Hub::default());
    let app = Arc::new(App {
        hub: hub.clone(),
        token: token.clone(),
        hello: serde_json::to_string(&hello).expect("hello serialises"),
        page: PAGE.replace("/*VIEWER_SCRIPT*/", SCRIPT),
    });
    let router = Router::new()
        .route("/", get(page))
        .route("/ws", get(socket))
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .with_state(app);
    let server = tokio::spawn(async move { axum::serve(listener, router).await });
    Ok(Running { addr, token, hub, server, render: None })
}

/// 128 random bits as hex.
fn random_token() -> Result<String, ViewerError> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| ViewerError::Token(e.to_string()))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn authorised(app: &App, query: &HashMap<String, String>) -> bool {
    let given = query.get("token").map(String::as_bytes).unwrap_or_default();
    let want = app.token.as_bytes();
    // Compared in full, so the time taken says nothing about how much matched.
    given.len() == want.len() && given.iter().zip(want).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
}

fn refused() -> Response {
    (StatusCode::FORBIDDEN, "this viewer needs the token of the URL it printed\n").into_response()
}

async fn page(State(app): State<Arc<App>>, Query(query): Query<HashMap<String, String>>) -> Response {
    if !authorised(&app, &query) {
        return refused();
    }
    ([(header::CACHE_CONTROL, "no-store")], Html(app.page.clone())).into_response()
}

async fn socket(
    State(app): State<Arc<App>>,
    Query(query): Query<HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Response {
    if !authorised(&app, &query) {
        return refused();
    }
    ws.max_message_size(MAX_MESSAGE_BYTES).max_frame_size(MAX_MESSAGE_BYTES).on_upgrade(move |s| view(app, s))
}

/// One page's view: its requests go to the hub, its frames come back through a channel.
async fn view(app: Arc<App>, mut socket: WebSocket) {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let id = app.hub.join(tx);
    if socket.send(Message::Text(app.hello.clone().into())).await.is_ok() {
        loop {
            tokio::select! {
                incoming = socket.recv() => match incoming {
                    Some(Ok(Message::Text(text))) => {
                        if let Some(reply) = handle(&app, id, text.as_str()) {
                            if socket.send(Message::Text(reply.into())).await.is_err() {
                                break;
                            }
                        }
                    }
                    Some(Ok(Message::Binary(_))) => {
                        let reply = error_text("binary messages are not understood: send JSON text");
                        if socket.send(Message::Text(reply.into())).await.is_err() {
                            break;
                        }
                    }
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                    Some(Ok(_)) => {}
                },
                outgoing = rx.recv() => {
                    let message = match outgoing {
                        Some(Outgoing::Frame(bytes)) => Message::Binary(bytes.into()),
                        Some(Outgoing::Error(e)) => Message::Text(error_text(&e).into()),
                        None => break,
                    };
                    if socket.send(message).await.is_err() {
                        break;
                    }
                }
            }
        }
    }
    app.hub.leave(id);
}

/// A page's text message: a request submitted (no reply), or the error reply.
fn handle(app: &App, id: u64, text: &str) -> Option<String> {
    match serde_json::from_str::<ClientMessage>(text) {
        Ok(ClientMessage::Render(r)) => match check_request(&r) {
            Ok(()) => {
                app.hub.submit(id, r);
                None
            }
            Err(e) => Some(error_text(&format!("render request {}: {e}", r.seq))),
        },
        Err(e) => Some(error_text(&format!("not a message this viewer understands: {e}"))),
    }
}

fn error_text(message: &str) -> String {
    serde_json::to_string(&ErrorReply::new(message)).expect("an error serialises")
}

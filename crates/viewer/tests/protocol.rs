//! The viewer's protocol with a WebSocket client: the first frame, its still equal to the
//! library's render byte for byte, stale requests dropped, malformed messages answered, the
//! token required, and a client that leaves mid-frame costing the others nothing.

use futures_util::{SinkExt, StreamExt};
use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::ScalarType;
use sortfirst::{encode_png_rgb, Camera, Options, Renderer, TransferFunction};
use sortfirst_viewer::protocol::{decode_frame, FrameHeader, Quality};
use sortfirst_viewer::{hello, histogram, start, Running, TfChoice};
use std::io::{Read, Write};
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

fn volume() -> sortfirst::Volume {
    generate(GeneratorKind::SheppLogan, [64, 64, 56], ScalarType::U8).unwrap()
}

fn tf() -> TransferFunction {
    TransferFunction::builtin("ct-bone").unwrap()
}

async fn viewer(units: usize) -> Running {
    let vol = volume();
    let options = if units > 1 { Options::sort_first(units) } else { Options::default() };
    let renderer = Renderer::from_volume(&vol, tf(), options).unwrap();
    let tf = TfChoice { preset: Some("ct-bone".into()), paraview: None, window: None };
    let h = hello(&renderer, "phantom", histogram(&vol), tf);
    start(renderer, h, "127.0.0.1:0".parse().unwrap()).await.unwrap()
}

async fn connect(v: &Running) -> (Socket, serde_json::Value) {
    let url = format!("ws://{}/ws?token={}", v.addr, v.token);
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let hello = next_text(&mut ws).await;
    assert_eq!(hello["type"], "hello");
    (ws, hello)
}

async fn next(ws: &mut Socket) -> Message {
    tokio::time::timeout(Duration::from_secs(60), ws.next()).await.expect("a message within 60 s").unwrap().unwrap()
}

async fn next_text(ws: &mut Socket) -> serde_json::Value {
    match next(ws).await {
        Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
        other => panic!("expected text, got {other:?}"),
    }
}

async fn next_frame(ws: &mut Socket) -> (FrameHeader, Vec<u8>) {
    match next(ws).await {
        Message::Binary(b) => {
            let (h, image) = decode_frame(&b).expect("a frame");
            (h, image.to_vec())
        }
        other => panic!("expected a frame, got {other:?}"),
    }
}

fn request(seq: u64, camera: &Camera, size: (u32, u32), interacting: bool) -> Message {
    let r = serde_json::json!({
        "type": "render", "seq": seq, "camera": camera, "width": size.0, "height": size.1,
        "interacting": interacting, "tf": {"preset": "ct-bone"},
    });
    Message::Text(r.to_string().into())
}

fn default_camera() -> Camera {
    Renderer::from_volume(&volume(), tf(), Options::default()).unwrap().default_camera()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_still_is_the_librarys_png_byte_for_byte_and_interaction_is_reduced_jpeg() {
    let v = viewer(3).await;
    let (mut ws, hello) = connect(&v).await;
    let camera: Camera = serde_json::from_value(hello["default_camera"].clone()).unwrap();
    assert_eq!(camera, default_camera());
    assert!(hello["presets"].as_array().unwrap().iter().any(|p| p["Name"] == "ct-bone"));
    assert_eq!(hello["histogram"]["bins"].as_array().unwrap().len(), 256);
    assert_eq!((hello["units"].as_u64(), hello["balance"].as_str()), (Some(3), Some("cost")));
    ws.send(request(1, &camera, (120, 90), false)).await.unwrap();
    let (h, png) = next_frame(&mut ws).await;
    assert_eq!((h.seq, h.width, h.height, h.quality, h.format.as_str()), (1, 120, 90, Quality::Still, "png"));
    assert_eq!(h.units.len(), 3, "three sort-first units report");
    let covered: usize = h.units.iter().map(|u| u.region[2] * u.region[3]).sum();
    assert_eq!(covered, 120 * 90, "the units' rectangles cover the image once");
    let want = Renderer::from_volume(&volume(), tf(), Options::default()).unwrap().render(&camera, 120, 90).unwrap();
    assert_eq!(png, encode_png_rgb(120, 90, &want.to_rgb8()).unwrap(), "the still is the PNG `render` writes");
    ws.send(request(2, &camera, (400, 300), true)).await.unwrap();
    let (h, jpeg) = next_frame(&mut ws).await;
    assert_eq!((h.seq, h.quality, h.format.as_str()), (2, Quality::Interactive, "jpeg"));
    assert!(h.width < 400 && h.height < 300, "reduced while interacting: {}x{}", h.width, h.height);
    assert_eq!(&jpeg[..2], &[0xff, 0xd8], "a JPEG");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stale_requests_are_dropped_and_the_newest_is_rendered() {
    let v = viewer(1).await;
    let (mut ws, _) = connect(&v).await;
    let camera = default_camera();
    // The first request renders while the others arrive; each replaces the one before it.
    for seq in 1..=6 {
        ws.send(request(seq, &camera, (900, 900), false)).await.unwrap();
    }
    let mut seen = Vec::new();
    while seen.last() != Some(&6) {
        seen.push(next_frame(&mut ws).await.0.seq);
    }
    assert!(seen.len() < 6, "stale requests were rendered: {seen:?}");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "frames in order: {seen:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_messages_get_an_error_and_the_connection_stays() {
    let v = viewer(1).await;
    let (mut ws, _) = connect(&v).await;
    let camera = default_camera();
    let bad = [
        "not json".to_string(),
        r#"{"type": "launch", "path": "/etc/passwd"}"#.to_string(),
        serde_json::json!({"type": "render", "seq": 1, "camera": camera, "width": 0, "height": 10, "tf": {"preset": "ct-bone"}}).to_string(),
        serde_json::json!({"type": "render", "seq": 2, "camera": camera, "width": 10, "height": 10, "tf": {"preset": "no-such"}}).to_string(),
        serde_json::json!({"type": "render", "seq": 3, "camera": {"position": [0, 0, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}, "width": 10, "height": 10, "tf": {"preset": "ct-bone"}}).to_string(),
    ];
    for text in &bad {
        ws.send(Message::Text(text.clone().into())).await.unwrap();
        let reply = next_text(&mut ws).await;
        assert_eq!(reply["type"], "error", "{text}");
        assert!(!reply["message"].as_str().unwrap().is_empty());
    }
    ws.send(Message::Binary(vec![1, 2, 3].into())).await.unwrap();
    assert_eq!(next_text(&mut ws).await["type"], "error");
    // Larger than the limit: the server closes that connection, and serves the next.
    let huge = "x".repeat(sortfirst_viewer::protocol::MAX_MESSAGE_BYTES + 1);
    let _ = ws.send(Message::Text(huge.into())).await;
    let (mut ws, _) = connect(&v).await;
    ws.send(request(7, &camera, (64, 48), false)).await.unwrap();
    assert_eq!(next_frame(&mut ws).await.0.seq, 7);
}

/// The HTTP status line of `GET path` on the viewer.
fn http_status(v: &Running, path: &str) -> String {
    let mut s = std::net::TcpStream::connect(v.addr).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    text.lines().next().unwrap_or_default().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_and_the_socket_need_the_token() {
    let v = viewer(1).await;
    assert_eq!(v.token.len(), 32);
    let (page_ok, page_none, page_wrong) = {
        let v = &v;
        tokio::task::block_in_place(|| {
            (
                http_status(v, &format!("/?token={}", v.token)),
                http_status(v, "/"),
                http_status(v, &format!("/?token={}", "0".repeat(32))),
            )
        })
    };
    assert!(page_ok.contains("200"), "{page_ok}");
    assert!(page_none.contains("403") && page_wrong.contains("403"), "{page_none} / {page_wrong}");
    for url in [format!("ws://{}/ws", v.addr), format!("ws://{}/ws?token=wrong", v.addr)] {
        let Err(err) = tokio_tungstenite::connect_async(url).await else { panic!("refused") };
        assert!(err.to_string().contains("403"), "{err}");
    }
    assert!(v.url().ends_with(&format!("/?token={}", v.token)) && v.url().starts_with("http://127.0.0.1:"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_leaves_mid_frame_costs_the_others_nothing() {
    let v = viewer(2).await;
    let camera = default_camera();
    let (mut gone, _) = connect(&v).await;
    gone.send(request(1, &camera, (1200, 1200), false)).await.unwrap();
    gone.close(None).await.unwrap();
    drop(gone);
    // Two tabs at once: both are served, in turn.
    let (mut a, _) = connect(&v).await;
    let (mut b, _) = connect(&v).await;
    a.send(request(10, &camera, (96, 80), false)).await.unwrap();
    b.send(request(20, &camera, (80, 96), false)).await.unwrap();
    let (ha, _) = next_frame(&mut a).await;
    let (hb, _) = next_frame(&mut b).await;
    assert_eq!((ha.seq, ha.width, hb.seq, hb.width), (10, 96, 20, 80));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_paraview_preset_and_a_window_from_the_page_are_rendered() {
    let v = viewer(1).await;
    let (mut ws, _) = connect(&v).await;
    let camera = default_camera();
    let send = |seq: u64, tf: serde_json::Value| {
        let r =
            serde_json::json!({"type": "render", "seq": seq, "camera": camera, "width": 80, "height": 64, "tf": tf});
        Message::Text(r.to_string().into())
    };
    ws.send(send(1, serde_json::json!({"preset": "ct-skin"}))).await.unwrap();
    let (_, skin) = next_frame(&mut ws).await;
    let edited = serde_json::json!({"Name": "edited", "ColorSpace": "RGB",
        "RGBPoints": [-1024, 0, 0, 0, 0, 0.96, 0.8, 0.68, 3071, 1, 1, 1],
        "Points": [-1024, 0, 0.5, 0, 100, 0.3, 0.5, 0, 247.4, 0.05, 0.5, 0, 3071, 0.6, 0.5, 0]});
    ws.send(send(2, serde_json::json!({"paraview": edited}))).await.unwrap();
    let (h, png) = next_frame(&mut ws).await;
    assert_eq!(h.seq, 2);
    let mut tf = TransferFunction::from_json_str(&edited.to_string(), None, std::path::Path::new("t")).unwrap();
    let want =
        Renderer::from_volume(&volume(), tf.clone(), Options::default()).unwrap().render(&camera, 80, 64).unwrap();
    assert_eq!(png, encode_png_rgb(80, 64, &want.to_rgb8()).unwrap());
    assert_ne!(png, skin);
    ws.send(send(3, serde_json::json!({"paraview": edited, "window": [0.0, 200.0]}))).await.unwrap();
    let (_, windowed) = next_frame(&mut ws).await;
    tf = tf.rescaled(tf.x_range(), (0.0, 200.0));
    let want = Renderer::from_volume(&volume(), tf, Options::default()).unwrap().render(&camera, 80, 64).unwrap();
    assert_eq!(windowed, encode_png_rgb(80, 64, &want.to_rgb8()).unwrap());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crop_box_and_clip_plane_from_the_page_are_the_librarys() {
    let v = viewer(2).await;
    let (mut ws, _) = connect(&v).await;
    let camera = default_camera();
    let crop = [[0.0f32, 0.2, 0.0], [0.6, 1.0, 1.0]];
    let plane = [[32.0f32, 30.0, 28.0], [0.3, 0.8, -0.5]];
    let r = serde_json::json!({"type": "render", "seq": 1, "camera": camera, "width": 72, "height": 60,
        "tf": {"preset": "ct-bone"}, "crop": crop, "clip_plane": plane});
    ws.send(Message::Text(r.to_string().into())).await.unwrap();
    let (_, png) = next_frame(&mut ws).await;
    let mut o = Options::default();
    o.params.clip = sortfirst::render::Clip { crop: Some(crop), plane: Some(plane) };
    let want = Renderer::from_volume(&volume(), tf(), o).unwrap().render(&camera, 72, 60).unwrap();
    assert_eq!(png, encode_png_rgb(72, 60, &want.to_rgb8()).unwrap());
    let plain = Renderer::from_volume(&volume(), tf(), Options::default()).unwrap().render(&camera, 72, 60).unwrap();
    assert_ne!(want, plain, "the clip cuts the picture");
    let bad = serde_json::json!({"type": "render", "seq": 2, "camera": camera, "width": 72, "height": 60,
        "tf": {"preset": "ct-bone"}, "crop": [[0.5, 0, 0], [0.4, 1, 1]]});
    ws.send(Message::Text(bad.to_string().into())).await.unwrap();
    assert!(next_text(&mut ws).await["message"].as_str().unwrap().contains("crop"));
}

/// The shadows toggle: a shadowed still is the library's shadowed render (the same units,
/// the shadows' default light; the headlight's shading, asked for too, left out) byte for
/// byte, and turning it off renders by (shaded) ray casting again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shadows_toggle_renders_the_librarys_shadowed_frames() {
    let v = viewer(2).await;
    let (mut ws, _) = connect(&v).await;
    let camera = default_camera();
    let shadowed = |seq: u64, on: bool| {
        let r = serde_json::json!({"type": "render", "seq": seq, "camera": camera, "width": 72, "height": 60,
            "tf": {"preset": "ct-bone"}, "shadows": on, "shade": true});
        Message::Text(r.to_string().into())
    };
    ws.send(shadowed(1, true)).await.unwrap();
    let (h, png) = next_frame(&mut ws).await;
    assert_eq!((h.seq, h.quality), (1, Quality::Still));
    assert_eq!(h.units.len(), 2, "both shadowed units are charted");
    assert!(h.units.iter().all(|u| u.render_ms > 0.0 && u.bricks > 0));
    let options = Options {
        distribution: sortfirst::Distribution::Shadows(sortfirst::Shadows::default()),
        ..Options::sort_first(2)
    };
    let want = Renderer::from_volume(&volume(), tf(), options).unwrap().render(&camera, 72, 60).unwrap();
    assert_eq!(png, encode_png_rgb(72, 60, &want.to_rgb8()).unwrap(), "the library's shadowed frame");
    let mut shaded = Options::sort_first(2);
    shaded.params.shading = Some(sortfirst::Shading::default());
    let plain = Renderer::from_volume(&volume(), tf(), shaded).unwrap().render(&camera, 72, 60).unwrap();
    assert_ne!(want, plain, "shadows change the picture");
    ws.send(shadowed(2, false)).await.unwrap();
    let (_, png) = next_frame(&mut ws).await;
    assert_eq!(png, encode_png_rgb(72, 60, &plain.to_rgb8()).unwrap(), "off again: shaded ray casting");
}

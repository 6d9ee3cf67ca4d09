//! The browser entry point: starts eframe on the page's canvas and reports
//! a failure to start in the page itself.

use std::cell::RefCell;

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

use crate::status::{Status, write_element};

/// A file picked in the page's `<input id="model_file">`: its name and its
/// bytes (or why they could not be read).
type Picked = Option<(String, Result<Vec<u8>, String>)>;

thread_local! {
    static PICKED: RefCell<Picked> = const { RefCell::new(None) };
    static REPAINT: RefCell<Option<egui::Context>> = const { RefCell::new(None) };
}

/// The file picked since the last call, if any.
pub(crate) fn take_picked() -> Picked {
    PICKED.with(|p| p.borrow_mut().take())
}

/// The context to wake when a picked file has been read.
pub(crate) fn set_repaint(ctx: egui::Context) {
    REPAINT.with(|r| *r.borrow_mut() = Some(ctx));
}

/// Reads the file chosen in `<input id="model_file">` whenever it changes.
fn watch_model_input() {
    let Some(input) = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("model_file"))
        .and_then(|e| e.dyn_into::<web_sys::HtmlInputElement>().ok())
    else {
        return;
    };
    let source = input.clone();
    let on_change = Closure::<dyn FnMut()>::new(move || {
        let Some(file) = source.files().and_then(|f| f.get(0)) else {
            return;
        };
        wasm_bindgen_futures::spawn_local(async move {
            let name = file.name();
            let bytes = wasm_bindgen_futures::JsFuture::from(file.array_buffer())
                .await
                .map(|buf| js_sys::Uint8Array::new(&buf).to_vec())
                .map_err(|e| format!("cannot read the file: {e:?}"));
            PICKED.with(|p| *p.borrow_mut() = Some((name, bytes)));
            REPAINT.with(|r| {
                if let Some(c) = r.borrow().as_ref() {
                    c.request_repaint();
                }
            });
        });
    });
    if input
        .add_event_listener_with_callback("change", on_change.as_ref().unchecked_ref())
        .is_ok()
    {
        // The listener lives as long as the page.
        on_change.forget();
    }
}

/// Id of the canvas in `static/index.html`.
const CANVAS_ID: &str = "unif_canvas";

fn fail(message: String) {
    log::error!("{message}");
    write_element("path", &format!("The demo could not start: {message}"));
    let status = Status {
        phase: "error".into(),
        error: Some(message),
        ..Status::default()
    };
    write_element("status", &status.to_json());
}

/// Called by the wasm-bindgen glue when the module is instantiated.
#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
    watch_model_input();
    wasm_bindgen_futures::spawn_local(async {
        let Some(canvas) = web_sys::window()
            .and_then(|w| w.document())
            .and_then(|d| d.get_element_by_id(CANVAS_ID))
            .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
        else {
            fail(format!("no <canvas id=\"{CANVAS_ID}\"> on the page"));
            return;
        };
        let query = web_sys::window()
            .and_then(|w| w.location().search().ok())
            .unwrap_or_default();
        let (options, mut notes) = crate::app::PageOptions::parse(&query);
        if !query.is_empty() {
            notes.insert(0, format!("URL options: {query}"));
        }
        let runner = eframe::WebRunner::new();
        let started = runner
            .start(
                canvas,
                eframe::WebOptions::default(),
                Box::new(move |cc| {
                    crate::WebApp::from_creation_context(cc, options, notes)
                        .map(|app| Box::new(app) as Box<dyn eframe::App>)
                        .map_err(|e| e.into())
                }),
            )
            .await;
        if let Err(e) = started {
            fail(format!("{e:?}"));
        }
    });
}

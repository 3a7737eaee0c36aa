// eagle_tuner's browser-side identity (app/drafts.py): the draft id the server issued this browser
// tab, which survives a reload (sessionStorage is per tab), and the author and lab group this
// browser last saved with (localStorage). Sent once per page load to a hidden text control, whose
// id the server passes; the server restores the tab's unsaved tuning kept under that id when it
// belongs to this browser's session (an HttpOnly cookie), and otherwise stores a fresh id here.
// The page never makes up an id.
((uuid) => {
  let id = null;
  try {
    id = sessionStorage.getItem("eagle_tuner.tab");
  } catch (e) { id = null; } // storage refused (privacy mode): no draft comes back after a reload
  let author = "", group = "";
  try {
    author = localStorage.getItem("eagle_tuner.author") || "";
    group = localStorage.getItem("eagle_tuner.group") || "";
  } catch (e) { /* nothing remembered */ }
  const send = (tries) => {
    const m = window.__viserMutable;
    if (m && typeof m.sendMessage === "function") {
      m.sendMessage({ type: "GuiUpdateMessage", uuid, updates: { value: JSON.stringify({ id, author, group }) } });
    } else if (tries > 0) {
      setTimeout(() => send(tries - 1), 100);
    }
  };
  send(100);
})

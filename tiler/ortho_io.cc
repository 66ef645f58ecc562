#include "tiler/ortho_io.h"

#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <OpenImageIO/imageio.h>
#include <geotiff.h>
#include <geotiffio.h>
#include <geovalues.h>
#include <tiffio.h>
#include <unistd.h>
#include <xtiffio.h>

#include <Eigen/Dense>
#include <GeographicLib/UTMUPS.hpp>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "base/file_util.h"
#include "tiler/extract.h"

namespace helimap::tiler {

namespace {

cv::Mat Rgba(const Orthomosaic& m) {
  cv::Mat rgba;
  std::vector<cv::Mat> ch;
  cv::split(m.bgr, ch);
  std::swap(ch[0], ch[2]);
  ch.push_back(m.alpha);
  cv::merge(ch, rgba);
  return rgba;
}

std::string TempPath(const std::string& path) {
  static int counter = 0;
  const size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "" : path.substr(0, slash + 1);
  const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  const size_t dot = base.find_last_of('.');
  const std::string ext = dot == std::string::npos ? "" : base.substr(dot);
  return dir + "." + base + ".tmp-" + std::to_string(getpid()) + "-" + std::to_string(counter++) +
         ext;
}

Status RenameInto(const std::string& tmp, const std::string& path) {
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    return Status::IoError(path + ": cannot rename the temporary file into place");
  }
  return Status::Ok();
}

}  // namespace

Expected<int> WriteTiledTiff(const Orthomosaic& mosaic, const std::string& path) {
  if (mosaic.bgr.empty()) return Status::InvalidArgument(path + ": empty orthomosaic");
  const std::string tmp = TempPath(path);
  const cv::Mat rgba = Rgba(mosaic);
  // OpenImageIO's TIFF writer has no AppendMIPLevel here; make_texture() (maketx) writes the
  // tiled MIP chain as TIFF subfiles, each level half the previous one (box filter).
  OIIO::ImageSpec in_spec(rgba.cols, rgba.rows, 4, OIIO::TypeDesc::UINT8);
  in_spec.alpha_channel = 3;
  OIIO::ImageBuf src(in_spec, const_cast<uint8_t*>(rgba.ptr<uint8_t>()));
  OIIO::ImageSpec config;
  config.tile_width = config.tile_height = 256;
  config.tile_depth = 1;
  config.attribute("compression", "zip");
  config.attribute("maketx:filtername", "box");
  config.attribute("maketx:fileformatname", "tiff");
  config.attribute("maketx:highlightcomp", 0);
  config.attribute("maketx:updatemode", 0);
  config.attribute("maketx:constant_color_detect", 0);
  config.attribute("maketx:opaque_detect", 0);
  config.attribute("Software", "helimap tiler");
  config.attribute("ImageDescription",
                   "helimap orthomosaic, gsd_m=" + std::to_string(mosaic.gsd_m));
  std::ostringstream log;
  if (!OIIO::ImageBufAlgo::make_texture(OIIO::ImageBufAlgo::MakeTxTexture, src, tmp, config,
                                        &log)) {
    std::remove(tmp.c_str());
    return Status::IoError(path + ": writing the tiled TIFF failed: " + OIIO::geterror() + " " +
                           log.str());
  }
  int levels = 1;
  for (int w = std::max(rgba.cols, rgba.rows); w > 1; w = (w + 1) / 2) ++levels;
  auto check = OIIO::ImageInput::open(tmp);
  if (check) {
    int n = 0;
    while (check->seek_subimage(0, n)) ++n;
    levels = n;
    check->close();
  }
  HELIMAP_RETURN_IF_ERROR(RenameInto(tmp, path));
  return levels;
}

namespace {
const char* kViewerHtml = R"HTML(<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>helimap orthomosaic</title>
<style>html,body{margin:0;height:100%;overflow:hidden;background:#222;font:12px sans-serif}
#map{position:absolute;inset:0;cursor:grab}#map img{position:absolute;image-rendering:auto}
#info{position:absolute;left:8px;bottom:8px;color:#eee;background:#0008;padding:4px 8px}</style>
</head><body><div id="map"></div><div id="info"></div>
<script>
// Self-contained XYZ viewer (Leaflet-style z/x/y tiles, no network). Drag to pan, wheel to zoom.
// With Leaflet: L.tileLayer('{z}/{x}/{y}.EXT', {maxNativeZoom: MAXZ}) on L.CRS.Simple.
const T=TILE, MAXZ=MAXZOOM, EXT='FORMAT', W=WIDTH, H=HEIGHT, GSD=GSDM, X0=X0M, YTOP=YTOPM;
const map=document.getElementById('map'), info=document.getElementById('info');
let scale=Math.min(innerWidth/W, innerHeight/H), ox=(innerWidth-W*scale)/2, oy=(innerHeight-H*scale)/2;
const cache={};
function draw(){
  const z=Math.max(0,Math.min(MAXZ,Math.ceil(MAXZ+Math.log2(scale)))), f=Math.pow(2,MAXZ-z);
  const size=T*f*scale; const used={};
  const x0=Math.max(0,Math.floor(-ox/size)), y0=Math.max(0,Math.floor(-oy/size));
  const x1=Math.min(Math.ceil(W/(T*f))-1,Math.floor((innerWidth-ox)/size));
  const y1=Math.min(Math.ceil(H/(T*f))-1,Math.floor((innerHeight-oy)/size));
  for(let y=y0;y<=y1;y++)for(let x=x0;x<=x1;x++){const k=z+'/'+x+'/'+y;used[k]=1;
    let im=cache[k]; if(!im){im=cache[k]=new Image();im.src=k+'.'+EXT;im.onerror=()=>{im.style.display='none'};map.appendChild(im);}
    im.style.left=(ox+x*size)+'px';im.style.top=(oy+y*size)+'px';im.style.width=im.style.height=size+'px';}
  for(const k in cache) if(!used[k]){cache[k].remove();delete cache[k];}
  info.textContent='zoom '+z+'/'+MAXZ+', '+(GSD/scale*1000).toFixed(1)+' mm per screen pixel';
}
let drag=null;
map.onmousedown=e=>{drag=[e.clientX-ox,e.clientY-oy]};onmouseup=()=>{drag=null};
onmousemove=e=>{if(drag){ox=e.clientX-drag[0];oy=e.clientY-drag[1];draw();}
  const u=(e.clientX-ox)/scale,v=(e.clientY-oy)/scale;
  if(!drag&&u>=0&&v>=0&&u<W&&v<H)info.textContent='map x '+(X0+u*GSD).toFixed(2)+' m, y '+(YTOP-v*GSD).toFixed(2)+' m';};
map.onwheel=e=>{e.preventDefault();const k=e.deltaY<0?1.25:0.8;ox=e.clientX-(e.clientX-ox)*k;oy=e.clientY-(e.clientY-oy)*k;scale*=k;draw();};
onresize=draw;draw();
</script></body></html>
)HTML";

void ReplaceAll(std::string* s, const std::string& from, const std::string& to) {
  for (size_t p = s->find(from); p != std::string::npos; p = s->find(from, p + to.size())) {
    s->replace(p, from.size(), to);
  }
}
}  // namespace

Expected<XyzSummary> WriteXyzTiles(const Orthomosaic& mosaic, const std::string& dir,
                                   const std::string& format, int tile_px) {
  if (format != "png" && format != "jpg") {
    return Status::InvalidArgument("XYZ tile format '" + format + "': expected png or jpg");
  }
  if (tile_px < 16) return Status::InvalidArgument("XYZ tile size must be >= 16 pixels");
  if (mosaic.bgr.empty()) return Status::InvalidArgument(dir + ": empty orthomosaic");
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir));
  XyzSummary summary;
  const int longest = std::max(mosaic.bgr.cols, mosaic.bgr.rows);
  while ((tile_px << summary.max_zoom) < longest) ++summary.max_zoom;
  cv::Mat bgra;
  {
    std::vector<cv::Mat> ch;
    cv::split(mosaic.bgr, ch);
    ch.push_back(mosaic.alpha);
    cv::merge(ch, bgra);
  }
  cv::Mat level = bgra;
  for (int z = summary.max_zoom; z >= 0; --z) {
    if (z != summary.max_zoom) {
      cv::Mat half;
      cv::resize(level, half,
                 cv::Size(std::max(1, (level.cols + 1) / 2), std::max(1, (level.rows + 1) / 2)), 0,
                 0, cv::INTER_AREA);
      level = half;
    }
    for (int ty = 0; ty * tile_px < level.rows; ++ty) {
      for (int tx = 0; tx * tile_px < level.cols; ++tx) {
        const cv::Rect r(tx * tile_px, ty * tile_px, std::min(tile_px, level.cols - tx * tile_px),
                         std::min(tile_px, level.rows - ty * tile_px));
        cv::Mat tile(tile_px, tile_px, CV_8UC4, cv::Scalar::all(0));
        level(r).copyTo(tile(cv::Rect(0, 0, r.width, r.height)));
        std::vector<cv::Mat> ch;
        cv::split(tile, ch);
        if (cv::countNonZero(ch[3]) == 0) continue;
        cv::Mat encoded_input = tile;
        if (format == "jpg") cv::cvtColor(tile, encoded_input, cv::COLOR_BGRA2BGR);
        std::vector<uint8_t> bytes;
        if (!cv::imencode("." + format, encoded_input, bytes)) {
          return Status::Internal("XYZ tile encoding failed");
        }
        const std::string tdir = dir + "/" + std::to_string(z) + "/" + std::to_string(tx);
        HELIMAP_RETURN_IF_ERROR(CreateDirectories(tdir));
        HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(tdir + "/" + std::to_string(ty) + "." + format,
                                                    bytes.data(), bytes.size()));
        ++summary.tiles;
      }
    }
  }
  std::string html = kViewerHtml;
  std::ostringstream num;
  num.precision(12);
  const auto n = [&](double v) {
    num.str("");
    num << v;
    return num.str();
  };
  ReplaceAll(&html, "TILE", std::to_string(tile_px));
  ReplaceAll(&html, "MAXZOOM", std::to_string(summary.max_zoom));
  ReplaceAll(&html, "MAXZ", std::to_string(summary.max_zoom));
  ReplaceAll(&html, "FORMAT", format);
  ReplaceAll(&html, "WIDTH", std::to_string(mosaic.bgr.cols));
  ReplaceAll(&html, "HEIGHT", std::to_string(mosaic.bgr.rows));
  ReplaceAll(&html, "GSDM", n(mosaic.gsd_m));
  ReplaceAll(&html, "X0M", n(mosaic.x0_m));
  ReplaceAll(&html, "YTOPM", n(mosaic.y_top_m));
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(dir + "/index.html", html));
  std::ostringstream json;
  json.precision(12);
  json << "{\"format\":\"" << format << "\",\"tile_px\":" << tile_px
       << ",\"max_zoom\":" << summary.max_zoom << ",\"width\":" << mosaic.bgr.cols
       << ",\"height\":" << mosaic.bgr.rows << ",\"gsd_m\":" << mosaic.gsd_m
       << ",\"map_from_pixel\":[" << mosaic.gsd_m << ",0," << mosaic.x0_m << ",0," << -mosaic.gsd_m
       << "," << mosaic.y_top_m << "]}\n";
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(dir + "/tiles.json", json.str()));
  return summary;
}

Expected<GeoTiffSummary> WriteGeoTiff(const Orthomosaic& mosaic, const featuredb::GeoFrame& geo,
                                      const std::string& path) {
  if (!geo.has_geo) {
    return Status::FailedPrecondition(path + ": the package is not geo-registered; no GeoTIFF");
  }
  if (mosaic.bgr.empty()) return Status::InvalidArgument(path + ": empty orthomosaic");
  const bool earth = std::abs(geo.ellipsoid.a_m - 6378137.0) < 1.0 &&
                     std::abs(geo.ellipsoid.f - 1 / 298.257223563) < 1e-9;
  GeoTiffSummary summary;
  // Exact conversion of a raster position (pixel corner convention = COLMAP pixel coordinates).
  const auto map_of = [&](double u, double v) {
    return Eigen::Vector2d(mosaic.x0_m + u * mosaic.gsd_m, mosaic.y_top_m - v * mosaic.gsd_m);
  };
  int zone = 0;
  bool north = true;
  {
    const auto centre = map_of(mosaic.bgr.cols / 2.0, mosaic.bgr.rows / 2.0);
    const auto g = GeodeticFromMap(geo, centre.x(), centre.y(), 0);
    if (earth) zone = GeographicLib::UTMUPS::StandardZone(g[0], g[1]), north = g[0] >= 0;
    if (earth && zone == GeographicLib::UTMUPS::UPS) {
      return Status::Unsupported(path + ": polar (UPS) maps are not supported");
    }
  }
  const auto crs_of = [&](double u, double v) {
    const auto m = map_of(u, v);
    const auto g = GeodeticFromMap(geo, m.x(), m.y(), 0);
    if (earth) {
      int z;
      bool n;
      double x, y;
      GeographicLib::UTMUPS::Forward(g[0], g[1], z, n, x, y, zone);
      return Eigen::Vector2d(x, y);
    }
    return Eigen::Vector2d(g[1], g[0]);  // lon, lat.
  };
  // Least-squares affine fit on a 9x9 raster grid.
  Eigen::MatrixXd a(81, 3);
  Eigen::MatrixXd b(81, 2);
  int k = 0;
  for (int i = 0; i < 9; ++i) {
    for (int j = 0; j < 9; ++j, ++k) {
      const double u = mosaic.bgr.cols * i / 8.0, v = mosaic.bgr.rows * j / 8.0;
      a.row(k) << u, v, 1;
      b.row(k) = crs_of(u, v).transpose();
    }
  }
  const Eigen::MatrixXd coef = a.colPivHouseholderQr().solve(b);  // 3x2.
  const Eigen::MatrixXd resid = a * coef - b;
  // Residual in pixels: divide by the CRS units per pixel.
  const double per_px = std::hypot(coef(0, 0), coef(0, 1));
  summary.fit_residual_px = resid.rowwise().norm().maxCoeff() / per_px;

  const std::string tmp = TempPath(path);
  TIFF* tif = XTIFFOpen(tmp.c_str(), "w");
  if (tif == nullptr) return Status::IoError(path + ": cannot create the GeoTIFF");
  const cv::Mat rgba = Rgba(mosaic);
  TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, static_cast<uint32_t>(rgba.cols));
  TIFFSetField(tif, TIFFTAG_IMAGELENGTH, static_cast<uint32_t>(rgba.rows));
  TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 4);
  TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 8);
  TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_RGB);
  TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
  TIFFSetField(tif, TIFFTAG_COMPRESSION, COMPRESSION_DEFLATE);
  uint16_t extra = EXTRASAMPLE_UNASSALPHA;
  TIFFSetField(tif, TIFFTAG_EXTRASAMPLES, 1, &extra);
  TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 16);
  TIFFSetField(tif, TIFFTAG_SOFTWARE, "helimap tiler");
  double matrix[16] = {coef(0, 0), coef(1, 0), 0, coef(2, 0), coef(0, 1), coef(1, 1), 0, coef(2, 1),
                       0,          0,          0, 0,          0,          0,          0, 1};
  TIFFSetField(tif, TIFFTAG_GEOTRANSMATRIX, 16, matrix);
  GTIF* gt = GTIFNew(tif);
  if (gt == nullptr) {
    XTIFFClose(tif);
    std::remove(tmp.c_str());
    return Status::Internal("libgeotiff: GTIFNew failed");
  }
  GTIFKeySet(gt, GTRasterTypeGeoKey, TYPE_SHORT, 1, RasterPixelIsArea);
  if (earth) {
    const int epsg = (north ? 32600 : 32700) + zone;
    summary.crs = "EPSG:" + std::to_string(epsg);
    GTIFKeySet(gt, GTModelTypeGeoKey, TYPE_SHORT, 1, ModelTypeProjected);
    GTIFKeySet(gt, ProjectedCSTypeGeoKey, TYPE_SHORT, 1, epsg);
    GTIFKeySet(gt, ProjLinearUnitsGeoKey, TYPE_SHORT, 1, Linear_Meter);
    GTIFKeySet(gt, GTCitationGeoKey, TYPE_ASCII, 0,
               ("WGS 84 / UTM zone " + std::to_string(zone) + (north ? "N" : "S")).c_str());
  } else {
    summary.crs = "user-defined geographic (" + geo.ellipsoid.name + ")";
    GTIFKeySet(gt, GTModelTypeGeoKey, TYPE_SHORT, 1, ModelTypeGeographic);
    GTIFKeySet(gt, GeographicTypeGeoKey, TYPE_SHORT, 1, KvUserDefined);
    GTIFKeySet(gt, GeogGeodeticDatumGeoKey, TYPE_SHORT, 1, KvUserDefined);
    GTIFKeySet(gt, GeogEllipsoidGeoKey, TYPE_SHORT, 1, KvUserDefined);
    GTIFKeySet(gt, GeogPrimeMeridianGeoKey, TYPE_SHORT, 1, KvUserDefined);
    GTIFKeySet(gt, GeogPrimeMeridianLongGeoKey, TYPE_DOUBLE, 1, 0.0);
    GTIFKeySet(gt, GeogAngularUnitsGeoKey, TYPE_SHORT, 1, Angular_Degree);
    GTIFKeySet(gt, GeogSemiMajorAxisGeoKey, TYPE_DOUBLE, 1, geo.ellipsoid.a_m);
    if (geo.ellipsoid.f > 0) {
      GTIFKeySet(gt, GeogInvFlatteningGeoKey, TYPE_DOUBLE, 1, 1.0 / geo.ellipsoid.f);
    } else {
      GTIFKeySet(gt, GeogSemiMinorAxisGeoKey, TYPE_DOUBLE, 1, geo.ellipsoid.a_m);
    }
    const std::string citation =
        "GCS_" + geo.ellipsoid.name + " (geodetic latitude, east longitude)";
    GTIFKeySet(gt, GeogCitationGeoKey, TYPE_ASCII, 0, citation.c_str());
    GTIFKeySet(gt, GTCitationGeoKey, TYPE_ASCII, 0, citation.c_str());
  }
  GTIFWriteKeys(gt);
  GTIFFree(gt);
  bool ok = true;
  for (int r = 0; r < rgba.rows && ok; ++r) {
    ok = TIFFWriteScanline(tif, const_cast<uint8_t*>(rgba.ptr<uint8_t>(r)),
                           static_cast<uint32_t>(r), 0) >= 0;
  }
  XTIFFClose(tif);
  if (!ok) {
    std::remove(tmp.c_str());
    return Status::IoError(path + ": writing the GeoTIFF rows failed");
  }
  HELIMAP_RETURN_IF_ERROR(RenameInto(tmp, path));
  return summary;
}

}  // namespace helimap::tiler
